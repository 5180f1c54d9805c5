"""The package's forces in your own OpenMM System and Simulation, with a custom reporter.

    python examples/own_simulation.py              # N = 6 -> own_simulation/second_moment.csv
    python examples/own_simulation.py -n 4 --dv 0.02

A plain ``openmm.System`` (one ``addParticle`` per sphere) gets the excluded-volume and
capillary forces from ``omm_colloid.add_colloid_forces``; an ``openmm.app.Simulation`` holds
it. The liquid volume is lowered by hand, ``V <- V (1 - dv)``, and at every volume the droplet
is loaded into the Context (``set_droplet_volume``) and the spheres relaxed with the
minimiser (``relax``: L-BFGS until the largest force is below 1e-4 gamma_D a). A reporter of
our own, following OpenMM's reporter interface, records V, R, the second moment and the
contacts; ``omm_colloid.report(simulation)`` calls the Simulation's reporters after each
minimisation (which takes no MD step, so OpenMM would not). A few seconds.
"""
import csv
import os

import openmm as mm
from openmm import app, unit

import omm_colloid as oc
from omm_colloid.cli import OneLineParser   # errors in one line, exit 2
from omm_colloid.system import MAX_SPHERES   # (more had been a traceback)
from omm_colloid.script_options import check_out_dir, integer, number   # one-line errors
from omm_colloid.geometry import liquid_volume
from omm_colloid.packing import contact_pairs, second_moment


class ClusterReporter:
    """OpenMM reporter: volume, droplet radius, second moment and contact count per report."""

    def __init__(self, path, colloids):
        self._fh = open(path, "w", newline="")
        self._csv = csv.writer(self._fh)
        self._csv.writerow(["volume", "droplet_radius", "second_moment", "n_contacts", "energy"])
        self.colloids = colloids
        self.droplet = None          # set by the drying loop: the current DropletState
        self.volume = float("nan")
        self.last = None

    def describeNextReport(self, simulation):
        return {"steps": 1, "periodic": None, "include": ["positions", "energy"]}

    def report(self, simulation, state):
        pos = state.getPositions(asNumpy=True).value_in_unit(unit.nanometer)  # nm = a
        M = second_moment(pos)
        nc = len(contact_pairs(pos, self.colloids.a))
        e = state.getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole)  # gamma_D a^2
        self.last = (self.volume, self.droplet.R, M, nc, e)
        self._csv.writerow([f"{x:.10g}" for x in self.last])

    def close(self):
        self._fh.close()


def main(argv=None):
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("-n", type=integer(2, MAX_SPHERES), default=6,
                   help="number of spheres (default 6)")
    p.add_argument("--dv", type=number(gt=0.0, lt=0.5), default=0.01,
                   help="relative volume step (default 0.01)")
    p.add_argument("--volume-ratio", type=number(gt=0.0, lt=1.0), default=1e-3,
                   help="stop when V has fallen to this fraction of the start (default 1e-3)")
    p.add_argument("--seed", type=integer(0), default=0)
    p.add_argument("--out", default="own_simulation")
    args = p.parse_args(argv)
    check_out_dir(p, args.out)   # made; a file given as --out: one line, exit 2

    colloids = oc.Colloids.uniform(args.n, 90.0)
    system = mm.System()
    for _ in range(colloids.n):
        system.addParticle(1.0)
    repulsion, capillary = oc.add_colloid_forces(system, colloids)
    simulation = app.Simulation(oc.make_topology(colloids.n), system,
                                mm.VerletIntegrator(0.001),
                                mm.Platform.getPlatformByName("Reference"))
    reporter = ClusterReporter(os.path.join(args.out, "second_moment.csv"), colloids)
    simulation.reporters.append(reporter)

    # start: the same random start as omm_colloid.dry(seed=...)
    start = oc.build(colloids, seed=args.seed)
    simulation.context.setPositions(start.positions)
    droplet = oc.set_droplet_radius(simulation.context, capillary, colloids, start.droplet.R)
    V0 = V = liquid_volume(droplet.R, colloids.a, colloids.theta_deg)
    while V > args.volume_ratio * V0:
        droplet = oc.set_droplet_volume(simulation.context, capillary, colloids, V,
                                        previous_radius=droplet.R)
        fmax = oc.relax(simulation)
        reporter.volume, reporter.droplet = V, droplet
        oc.report(simulation)
        V *= 1.0 - args.dv
    reporter.close()
    Vf, Rf, M, nc, _ = reporter.last
    print(f"N = {colloids.n}: final V = {Vf:.4g} a^3, R = {Rf:.4f} a, M = {M:.4f} a^2, "
          f"{nc} contacts, largest force {fmax:.2e} gamma_D a")
    print(f"wrote {os.path.join(args.out, 'second_moment.csv')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
