#!/usr/bin/env python3
"""Compare two `radsurf` binaries' canonical maps on the same record sets.

A change to the canonical solve or to the source search should keep what the maps say.
This script makes record sets once, then runs `radsurf map reconstruct` with each binary on
every set and prints, per set, both solve times, whether the layer digests are equal, the
count-rate errors, the phantom fractions, and the found sources where they differ (rounded
to 0.1 m and 1 cps). It ends with the total solve time of each binary.

    python3 docs/compare-canonical.py --make DIR --binary target/release/radsurf
    python3 docs/compare-canonical.py --sets DIR --base OLD/radsurf --new target/release/radsurf

`--make` runs `radsurf sim --scenario F --strategy S --seed N --sources-every 0 --json --out`
for the shipped point and area scenarios, surf and the lawnmower, seeds 1-2, and writes each
mission's records cut at 300 and 600 s beside it (the maps of a mission under way). Session 23
(docs/strategies.md) used these 84 sets and long_strip's seed 4 (`--scenarios long_strip
--seeds 4`), 90 in all, and two more cut at 840 s by hand. Exits non-zero if a binary fails.
"""
import argparse
import csv
import json
import os
import pathlib
import subprocess
import sys

SCENARIOS = ["default", "close_pair", "weak_strong", "long_strip", "hexagon", "road_spill",
             "patch_and_source"]
ROOT = pathlib.Path(__file__).resolve().parent.parent


def make(out: pathlib.Path, binary: str, seeds: list[int], scenarios: list[str]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for sc in scenarios:
        for strategy in ["surf", "lawnmower"]:
            for seed in seeds:
                d = out / f"{sc}_{strategy}_{seed}"
                cmd = [binary, "sim", "--scenario", str(ROOT / "deploy/scenarios" / f"{sc}.toml"),
                       "--strategy", strategy, "--seed", str(seed), "--sources-every", "0",
                       "--json", "--out", str(d)]
                print(" ".join(cmd), file=sys.stderr, flush=True)
                subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
                for cut in [300, 600]:
                    c = out / f"cut{cut}_{d.name}"
                    c.mkdir(exist_ok=True)
                    (c / "scenario.toml").write_bytes((d / "scenario.toml").read_bytes())
                    with open(d / "records.csv", newline="") as f:
                        rows = list(csv.reader(f))
                    t1 = rows[0].index("t1")
                    with open(c / "records.csv", "w", newline="") as f:
                        w = csv.writer(f)
                        w.writerow(rows[0])
                        w.writerows(r for r in rows[1:] if float(r[t1]) <= cut)


def reconstruct(binary: str, d: pathlib.Path) -> dict:
    p = subprocess.run([binary, "map", "reconstruct", "--scenario", str(d / "scenario.toml"),
                        "--records", str(d / "records.csv"), "--json"],
                       capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"{binary} failed on {d}: {p.stderr.strip()}")
    return json.loads(p.stdout)


def found(r: dict) -> list:
    return [(round(x["position"][0], 1), round(x["position"][1], 1), round(x["activity"]))
            for x in r["found"]]


def compare(sets: pathlib.Path, base: str, new: str) -> None:
    dirs = sorted(d for d in sets.iterdir() if (d / "records.csv").is_file())
    if not dirs:
        sys.exit(f"no record sets (DIR/*/records.csv) under {sets}")
    total = [0.0, 0.0]
    same = 0
    for d in dirs:
        a, n = reconstruct(base, d), reconstruct(new, d)
        total[0] += a["solve_s"]
        total[1] += n["solve_s"]
        equal = a["layers_digest"] == n["layers_digest"]
        same += equal
        moved = "" if found(a) == found(n) else f" found {found(a)} -> {found(n)}"
        print(f"{d.name} t {a['solve_s']:.2f}->{n['solve_s']:.2f} {'SAME' if equal else 'diff'}"
              f" crr {a['count_rate_rel_rmse']:.4f}->{n['count_rate_rel_rmse']:.4f}"
              f" phantom {a['phantom_activity_fraction']:.3f}->{n['phantom_activity_fraction']:.3f}"
              f"{moved}", flush=True)
    print(f"{same} of {len(dirs)} with the same digest; solve_s in all: base {total[0]:.2f},"
          f" new {total[1]:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--make", type=pathlib.Path, help="write record sets into this directory")
    ap.add_argument("--binary", default=str(ROOT / "target/release/radsurf"))
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--sets", type=pathlib.Path, help="compare on the record sets here")
    ap.add_argument("--base", help="the binary before the change")
    ap.add_argument("--new", default=str(ROOT / "target/release/radsurf"))
    a = ap.parse_args()
    if a.make:
        make(a.make, a.binary, [int(s) for s in a.seeds.split(",")], a.scenarios.split(","))
    if a.sets:
        if not a.base:
            sys.exit("--sets needs --base (the binary before the change)")
        compare(a.sets, a.base, a.new)
    if not (a.make or a.sets):
        ap.error("nothing to do: give --make DIR and/or --sets DIR --base BIN")


if __name__ == "__main__":
    main()
