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

def paper_model_mean_error():
    """The paper's own mean relative error ``|M_m - M_exp| / M_exp`` over N = 3..14 of
    :data:`PAPER_TABLE2`, as a fraction (dimensionless; 0.0080, i.e. 0.80 %)."""
    errs = [abs(m - e) / e for e, m, _ in PAPER_TABLE2.values()]
    return sum(errs) / len(errs)


#: Figure 3 (N = 9): second moment at the critical packing and at the end.
PAPER_FIG3 = {"M_critical": 27.0, "M_final_simulation": 25.946, "M_final_theory": 25.899}

#: Figure 3's inserts (a)-(d): M of the four snapshots of the paper's simulation (a^2).
PAPER_FIG3_INSERTS = (45.058, 35.014, 27.016, 25.946)

#: Figure 5 (N = 9; key "n1,n2": n1 spheres at 160 deg, n2 at 20 deg): final M of the paper's
#: full surface-energy simulations (a^2).
PAPER_FIG5 = {"2,7": 27.706, "4,5": 27.706, "6,3": 29.780, "8,1": 30.754}


#: Table 1 (critical packings; N: n_c, n_f, n_m with n_m = 2N - 2 + n_f - n_c; 15a and 15b
#: have the same counts).
PAPER_TABLE1 = {4: (6, 1, 1), 5: (6, 1, 3), 6: (12, 3, 1), 7: (12, 1, 1), 8: (16, 3, 1),
                9: (18, 3, 1), 10: (19, 2, 1), 11: (25, 6, 1), 12: (30, 9, 1), 13: (24, 1, 1),
                14: (28, 3, 1), 15: (30, 3, 1), 16: (32, 3, 1), 17: (34, 3, 1), 18: (34, 1, 1),
                19: (34, 1, 3), 20: (39, 6, 5), 21: (40, 1, 1), 22: (42, 1, 1), 23: (43, 2, 3),
                24: (60, 15, 1), 25: (48, 1, 1), 26: (46, 1, 5), 27: (52, 1, 1), 28: (52, 1, 3),
                29: (54, 1, 3)}
