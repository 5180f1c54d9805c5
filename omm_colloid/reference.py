"""Published numbers, used only as the reference column of comparisons (never as output).

Lauga & Brenner, PRL 93, 238301 (2004), Table 2: final second moment (units of a^2) of the
experiments of Manoharan, Elsesser & Pine, Science 301, 483 (2003) (``M_exp``, spheres assumed
perfect), of the paper's linear-law model (``M_m``) and the minimal second moment of Sloane,
Hardin, Duff & Conway, Discrete Comput. Geom. 14, 237 (1995) (``M_2``).
"""

#: N -> (M_exp, M_m, M_2)
PAPER_TABLE2 = {
    3: (4.0, 4.0, 4.0), 4: (6.0, 6.0, 6.0), 5: (9.333, 9.333, 9.333), 6: (12.0, 12.0, 12.0),
    7: (16.683, 17.100, 16.683), 8: (21.157, 21.657, 21.157), 9: (25.899, 25.899, 25.899),
    10: (31.828, 31.828, 31.828), 11: (37.835, 37.929, 37.835), 12: (43.416, 43.416, 42.816),
    13: (51.316, 52.690, 47.701), 14: (59.225, 60.279, 54.878),
}

#: The paper's own mean |M_m - M_exp| / M_exp over N = 3..14 (computed from the table: 0.80 %).
def paper_model_mean_error():
    errs = [abs(m - e) / e for e, m, _ in PAPER_TABLE2.values()]
    return sum(errs) / len(errs)


#: Figure 3 (N = 9): second moment at the critical packing and at the end.
PAPER_FIG3 = {"M_critical": 27.0, "M_final_simulation": 25.946, "M_final_theory": 25.899}
