"""Step-test the simulated quadrotor and compare with the planner's packaged model.

Prints s(t) (velocity per unit step) of a fresh measurement next to
``dfm2.planning.response.QUADX_HORIZONTAL`` and the first-order τ = 0.5 s model the
planner used before, and the position error each model makes over the 2 s horizon.
``--write`` replaces the packaged table (src/dfm2/planning/data/).

    python benchmarks/identify_response.py [--step 1.5] [--seed 1] [--write]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from dfm2.planning.response import QUADX_HORIZONTAL, StepResponse
from dfm2.sim.drone.identify import measure_step_response

PACKAGED = Path(__file__).resolve().parents[1] / "src/dfm2/planning/data/quadx_horizontal_step.json"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--axis", default="x", choices=("x", "z"))
    ap.add_argument("--step", type=float, default=1.5, help="setpoint step [m/s]")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--write", action="store_true", help="replace the packaged table")
    args = ap.parse_args()
    measured = measure_step_response(args.axis, args.step, seed=args.seed)
    first_order = StepResponse.first_order(0.5)
    t = np.array([0.2, 0.4, 0.6, 0.8, 1.0, 1.5, 2.0, 3.0, 5.0, 10.0])
    print(f"{'t [s]':>6} {'measured':>9} {'packaged':>9} {'tau 0.5':>8}   s(t)")
    models = (measured, QUADX_HORIZONTAL, first_order)
    for row in zip(t, *(m.velocity(t) for m in models), strict=True):
        print(f"{row[0]:6.1f} {row[1]:9.3f} {row[2]:9.3f} {row[3]:8.3f}")
    h = np.linspace(0, 2.0, 21)
    for name, model in (("packaged", QUADX_HORIZONTAL), ("tau 0.5", first_order)):
        err = args.step * np.abs(model.distance(h) - measured.distance(h))
        print(f"max position error over 2 s from hover, {name}: {err.max():.3f} m")
    if args.write:
        measured.to_json(PACKAGED)
        print(f"wrote {PACKAGED}")


if __name__ == "__main__":
    main()
