"""One design started heading +y and heading -y on a grid preset (docs/validation.md, "Swimming direction").

    python docs/validation/swimming_direction.py --grid coarse --design 0.953,0.891,-0.996 --threads 1

A swimmer in a fluid at rest swims the same whichever way it heads; the paper's boxes are not symmetric about its
start, so the two runs differ by what the grid does to the wake that trails into the short side. Prints one JSON
line per heading (the heading `wake_heading` picks first) and the change from the other one to it.
"""
import argparse
import json

from swimopt.optim.study import load_preset
from swimopt.solver.fsi import LBMEnvironment, wake_heading

KEYS = ("speed", "work", "positive_work", "negative_work", "efficiency", "displacement", "rotation", "mach_max",
        "wall_s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="ref3")
    parser.add_argument("--objective", default="speed")
    parser.add_argument("--grid", default="coarse")
    parser.add_argument("--design", required=True, help="the free parameters, comma-separated, in the preset's order")
    parser.add_argument("--cycles", type=int, help="periods from rest (default the case's, 30)")
    parser.add_argument("--threads", type=int)
    args = parser.parse_args()
    study = load_preset(args.preset).with_objective(args.objective)
    body, gait = study.configs([float(v) for v in args.design.split(",")])
    env = LBMEnvironment(study.case, study.objective, args.grid, cycles=args.cycles, threads=args.threads)
    chosen = wake_heading(body, gait, env.grid_config)
    records = {}
    for heading in (chosen, -chosen):
        env.heading = heading
        record = env.evaluate_one(body, gait)
        records[heading] = record
        print(json.dumps({"grid": args.grid, "design": study.values(study.design_of(body, gait)),
                          "heading": heading, "picked": heading == chosen, "status": record["status"],
                          **{k: record.get(k) for k in KEYS}}), flush=True)
    a, b = records[chosen], records[-chosen]
    if a["status"] == b["status"] == "ok":
        print(json.dumps({f"{k}_change_percent": 100 * (a[k] / b[k] - 1) for k in ("speed", "work", "efficiency")}))


if __name__ == "__main__":
    main()
