"""`rendezvous bench fly`: the closed loop on the J3Cub paper configs, and the demo's wall time.

For each config (default configs/paper-{v,line,column}-j3cub.toml): plan it once, then fly that
plan through the whole loop (`rendezvous.workflows.fly.fly`: export, upload over MAVLink verified by download,
SITL flight, report) in calm air and in each wind the planner did not know about (default 5 m/s
from the south and 5 m/s from the west). Targets in calm air: arrival spread <= 0.5 s, formation
error <= 10 m, separation >= 100 m throughout, no obstacle entered; the windy figures are
reported. Then the demo (`rendezvous demo`) as a user runs it, in a fresh Python process, timed
from start to exit (target under 30 s). Writes DIR/bench_fly.json, DIR/bench_fly.png and every
flight's outputs under DIR/<config>/<case>/.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from rendezvous.infra.output import write_json
from rendezvous.infra.resources import config_path

DEFAULT_CONFIGS = tuple(config_path(f"paper-{s}-j3cub.toml") for s in ("v", "line", "column"))
DEFAULT_WINDS = ((5.0, 0.0), (0.0, 5.0))
TARGETS = {"arrival_spread_s": 0.5, "formation_error_m": 10.0, "separation_m": 100.0,
           "obstacle_clearance_m": 0.0, "demo_wall_s": 30.0}


def _case_name(wind: tuple[float, float]) -> str:
    return "calm" if not any(wind) else f"wind-{wind[0]:g}N-{wind[1]:g}E"


def _meets(fig: dict[str, Any]) -> dict[str, bool]:
    clr = fig["min_obstacle_clearance_m"]
    return {"arrival_spread": fig["arrival_spread_s"] <= TARGETS["arrival_spread_s"],
            "formation_error": fig["formation_error_max_m"] <= TARGETS["formation_error_m"],
            "separation": fig["min_separation_m"] >= TARGETS["separation_m"],
            "obstacle_clearance": clr is None or clr >= TARGETS["obstacle_clearance_m"]}


def _fly_case(scenario: Any, plan: Any, wind: tuple[float, float], out: Path) -> dict[str, Any]:
    from rendezvous.sim.report import summary_figures, uav_table
    from rendezvous.workflows.fly import FlyOptions, fly

    t0 = time.perf_counter()
    result = fly(scenario, out, plan, options=FlyOptions(wind=wind, quiet=True))
    wall = time.perf_counter() - t0
    r = result.report
    fig = summary_figures(r)
    meets = _meets(fig)
    flag = "" if not any(wind) else "  (unknown wind: figures reported)"
    print(f"\n{scenario.name}, {_case_name(wind)}: spread {fig['arrival_spread_s']:.2f} s, formation "
          f"max {fig['formation_error_max_m']:.1f} m (rms {fig['formation_error_rms_m']:.1f}), min "
          f"separation {fig['min_separation_m']:.1f} m, min obstacle clearance "
          + ("none" if fig["min_obstacle_clearance_m"] is None else
             f"{fig['min_obstacle_clearance_m']:.1f} m")
          + f", checks {'pass' if r['pass'] else 'FAIL ' + ','.join(fig['failed'])}; {wall:.1f} s wall{flag}")
    if not any(wind):
        missed = [k for k, ok in meets.items() if not ok]
        print("  targets " + ("met" if not missed else "MISSED: " + ", ".join(missed)))
    print("  " + uav_table(r).replace("\n", "\n  "))
    return {"scenario": scenario.name, "case": _case_name(wind), "wind_mps": list(wind),
            "figures": fig, "targets_met": meets, "wall_s": wall, "wall_time_s": r["wall_time_s"],
            "uavs": {u: {"arrival_delay_s": d["arrival_delay_s"], "formation_error_m": d["formation_error_m"],
                         "tracking_rms_m": r["tracking_error_m"][u]["rms"],
                         "tracking_max_m": r["tracking_error_m"][u]["max"]}
                     for u, d in r["uavs"].items()},
            "out": str(out)}


def _demo(out: Path) -> dict[str, Any]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "rendezvous.cli.main", "demo", "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - t0
    import json

    inner = {}
    report = out / "report.json"
    if report.is_file():
        inner = json.loads(report.read_text())["wall_time_s"]
    ok = wall < TARGETS["demo_wall_s"]
    print(f"\ndemo (a fresh `python -m rendezvous.cli.main demo`, exit {proc.returncode}): "
          f"{wall:.1f} s of wall time "
          f"(target < {TARGETS['demo_wall_s']:g} s: {'met' if ok else 'MISSED'})")
    if inner:
        print("  inside: " + ", ".join(f"{k[:-2]} {v:.2f} s" for k, v in inner.items()))
    return {"wall_s": wall, "exit": proc.returncode, "inside_s": inner, "target_met": ok}


def _plot(cases: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    labels = [f"{c['scenario'].replace('paper-', '').replace('-j3cub', '')}\n{c['case']}" for c in cases]
    panels = [("arrival spread (s)", [c["figures"]["arrival_spread_s"] for c in cases],
               TARGETS["arrival_spread_s"]),
              ("formation error, max (m)", [c["figures"]["formation_error_max_m"] for c in cases],
               TARGETS["formation_error_m"]),
              ("min separation (m)", [c["figures"]["min_separation_m"] for c in cases],
               TARGETS["separation_m"]),
              ("min obstacle clearance (m)", [c["figures"]["min_obstacle_clearance_m"] or 0.0
                                              for c in cases], TARGETS["obstacle_clearance_m"])]
    fig, axes = plt.subplots(len(panels), 1, figsize=(max(8, 1.1 * len(cases)), 10), sharex=True)
    x = np.arange(len(cases))
    colors = ["tab:blue" if c["case"] == "calm" else "tab:orange" for c in cases]
    for ax, (title, values, target) in zip(axes, panels, strict=True):
        ax.bar(x, values, color=colors)
        ax.axhline(target, color="tab:red", ls="--", lw=1.0, label=f"calm-air target {target:g}")
        for xi, v in zip(x, values, strict=True):
            ax.text(xi, v, f"{v:.2f}", ha="center", va="bottom", fontsize=7)
        ax.set_ylabel(title, fontsize=8)
        ax.grid(True, axis="y", lw=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[-1].set_xticks(x, labels, fontsize=7)
    axes[0].set_title("closed-loop SITL flights of the J3Cub paper configs (blue calm, orange unknown wind)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(configs: list[Path] | None, winds: list[list[float]] | None, demo: bool, out: Path) -> int:
    from rendezvous.planner.hierarchy import PlanOptions
    from rendezvous.planner.scenario import load_scenario
    from rendezvous.workflows.plan import run_plan

    paths = [Path(p) for p in (configs or DEFAULT_CONFIGS)]
    wind_cases = [tuple(w) for w in winds] if winds else list(DEFAULT_WINDS)
    out.mkdir(parents=True, exist_ok=True)
    cases: list[dict[str, Any]] = []
    plans: dict[str, Any] = {}
    print("closed-loop benchmark: plan, export, upload over MAVLink, SITL flight, report "
          f"(J3Cub, calm and {len(wind_cases)} unknown winds)")
    for path in paths:
        scenario = load_scenario(path)
        t0 = time.perf_counter()
        plan = run_plan(scenario, PlanOptions(), quiet=True)
        plans[scenario.name] = {"status": plan.status, "plan_s": time.perf_counter() - t0}
        print(f"\nplanned {scenario.name}: {plan.status} in {plans[scenario.name]['plan_s']:.2f} s")
        for wind in [(0.0, 0.0), *wind_cases]:
            cases.append(_fly_case(scenario, plan, wind, out / scenario.name / _case_name(wind)))
    demo_result = _demo(out / "demo") if demo else None
    calm = [c for c in cases if c["case"] == "calm"]
    all_met = all(all(c["targets_met"].values()) for c in calm) and (demo_result is None
                                                                    or demo_result["target_met"])
    print(f"\ncalm-air targets (spread <= {TARGETS['arrival_spread_s']:g} s, formation <= "
          f"{TARGETS['formation_error_m']:g} m, separation >= {TARGETS['separation_m']:g} m, no obstacle "
          f"entered): " + ("all met" if all_met else "NOT all met") + "; timings are wall time on a shared "
          "2-core machine (noisy upper bounds)")
    write_json(out / "bench_fly.json", {"targets": TARGETS, "plans": plans, "cases": cases,
                                        "demo": demo_result})
    _plot(cases, out / "bench_fly.png")
    print(f"wrote {out / 'bench_fly.json'} and {out / 'bench_fly.png'}")
    return 0
