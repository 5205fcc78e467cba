"""`rendezvous bench airframe`: plans the airframe can fly, measured in closed loop.

For each J3Cub paper config, and each of "with the energy-rate constraint" (the config as it is)
and "box bounds only" (the same config without `[limits.energy_rate]`), three flights through the
whole loop (`rendezvous.workflows.fly.fly`: plan, export, upload over MAVLink, SITL, report):
- calm: planned and flown in calm air (targets: arrival spread <= 0.3 s, formation error <= 5 m,
  separation >= R throughout);
- known wind: 5 m/s (default from the west) in the plan's `[wind]` and in the flight (targets:
  spread <= 0.5 s, formation error <= 10 m, separation >= R);
- unknown wind: planned calm, flown in the same wind (figures reported).
Writes DIR/bench_airframe.json and a table; every flight's outputs stay under DIR.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

from rendezvous.infra.output import write_json
from rendezvous.infra.progress import Progress
from rendezvous.infra.resources import config_path
from rendezvous.planner.scenario import load_scenario

CONFIGS = tuple(config_path(f"paper-{s}-j3cub.toml") for s in ("v", "line", "column"))
TARGETS = {"calm": {"arrival_spread_s": 0.3, "formation_error_m": 5.0},
           "known wind": {"arrival_spread_s": 0.5, "formation_error_m": 10.0}}


def run(configs: list[Path], wind: tuple[float, float], out: Path) -> int:
    from rendezvous.sim.report import summary_figures
    from rendezvous.workflows.fly import FlyOptions, fly

    rows: list[dict[str, Any]] = []
    cases = [(c, energy, case) for c in configs for energy in (True, False)
             for case in ("calm", "known wind", "unknown wind")]
    with Progress("bench airframe") as progress:
        for k, (path, energy, case) in enumerate(cases, start=1):
            base = load_scenario(path)
            s = base if energy else base.with_changes(limits=replace(base.limits, energy_rate=None))
            flight_wind: tuple[float, float] | None = None
            if case == "known wind":
                s = s.with_changes(wind=wind)
            elif case == "unknown wind":
                flight_wind = wind
            label = f"{s.name} {'energy' if energy else 'box'} {case}"
            progress.update(f"{label} ({k}/{len(cases)})", force=True)
            where = out / s.name / ("energy" if energy else "box") / case.replace(" ", "-")
            res = fly(s, where, options=FlyOptions(wind=flight_wind, quiet=True))
            fig = summary_figures(res.report)
            fig["separation_ok"] = fig["min_separation_m"] >= s.separation
            rows.append({"config": s.name, "energy_constraint": energy, "case": case,
                         "wind_mps": list(wind) if case != "calm" else [0.0, 0.0],
                         "plan_status": res.plan.status, "objective": res.plan.objective, **fig})
    _print(rows)
    write_json(out / "bench_airframe.json", {"rows": rows, "targets": TARGETS,
                                             "wind_mps": list(wind)})
    print(f"wrote {out / 'bench_airframe.json'}")
    return 0


def _print(rows: list[dict[str, Any]]) -> None:
    print(f"{'config':<19} {'limits':<7} {'case':<13} {'spread s':>8} {'form. m':>8} {'sep m':>7} "
          f"{'clear m':>8}  targets")
    for r in rows:
        t = TARGETS.get(r["case"])
        verdict = "-"
        if t is not None:
            ok = (r["arrival_spread_s"] <= t["arrival_spread_s"]
                  and r["formation_error_max_m"] <= t["formation_error_m"] and r["separation_ok"])
            verdict = "met" if ok else "missed"
        clr = r["min_obstacle_clearance_m"]
        print(f"{r['config']:<19} {'energy' if r['energy_constraint'] else 'box':<7} {r['case']:<13} "
              f"{r['arrival_spread_s']:>8.3f} {r['formation_error_max_m']:>8.2f} "
              f"{r['min_separation_m']:>7.1f} {clr if clr is None else round(clr, 1)!s:>8}  {verdict}")


def cmd_bench_airframe(args: argparse.Namespace) -> int:
    return run(list(args.configs or CONFIGS), tuple(args.wind), Path(args.out))


def register_bench(bench: Any) -> None:
    b = bench.add_parser("airframe", help="calm, known and unknown wind, with and without "
                                          "the energy constraint (J3Cub paper configs)")
    b.add_argument("--configs", type=Path, nargs="+", default=None, metavar="SCENARIO.toml")
    b.add_argument("--wind", type=float, nargs=2, default=[0.0, 5.0], metavar=("N", "E"))
    b.add_argument("--out", type=Path, default=Path("out/bench-airframe"), metavar="DIR")
    b.set_defaults(func=cmd_bench_airframe)
