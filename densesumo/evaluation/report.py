"""summary.json, report.md (the paper's Tables II/III layout, with its numbers), Fig. 4 heatmaps."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from densesumo.atomic import write_text
from densesumo.episode import FAILURES, HARD_BRAKE_MPS2, RELAXED_MIN_STEPS
from densesumo.evaluation.experiments import DRIVERS, HEATMAP_GAPS, HEATMAP_N
from densesumo.fault import COLLISION_CLASSES, is_creep
from densesumo.stats import wilson

# The paper's Tables II and III (3 lanes, N = 60): success %, M1 mean ± std (s), M2 mean ± std (m).
PAPER = {
    ("E1", "PPO (paper)"): {"cooperative": (90, 11.66, 5.07, 0.38, 0.23), "mixed": (90.5, 11.10, 4.99, 0.32, 0.21),
                            "aggressive": (87, 11.51, 5.04, 0.30, 0.19)},
    ("E1", "MPC(3,0.5,2) (paper)"): {"cooperative": (28.43, 19.64, None, 0.37, None),
                                     "mixed": (30.61, 14.78, None, 0.39, None),
                                     "aggressive": (22.73, 14.72, None, 0.42, None)},
    ("E2", "PPO (paper)"): {"cooperative": (85.5, 16.40, 9.07, 0.38, 0.24), "mixed": (87, 18.02, 9.58, 0.35, 0.23),
                            "aggressive": (80, 17.99, 9.94, 0.37, 0.23)},
    ("E2", "MPC(3,0.25,2) (paper)"): {"cooperative": (25.95, 14.69, None, 0.38, None),
                                      "mixed": (21.62, 8.43, None, 0.32, None),
                                      "aggressive": (20.63, 8.71, None, 0.39, None)},
    ("E2", "SGAN+MPC (paper, relaxed)"): {"cooperative": (99, 23.97, None, 0.49, None),
                                         "mixed": (97, 25.76, None, 0.42, None),
                                         "aggressive": (81, 29.32, None, 0.30, None)},
}


def _f(v: str) -> float:
    return float(v) if v not in ("", None) else float("nan")


def _mean_std(values: list[float]) -> tuple[float | None, float | None]:
    vals = [v for v in values if not math.isnan(v)]
    if not vals:
        return None, None
    return float(np.mean(vals)), float(np.std(vals))


def _true(v: str) -> bool:
    return v == "True"


RULE_COLUMNS = {"strict": ("strict_success", "min_distance"), "paper": ("paper_success", "min_distance_paper"),
                "authors": ("authors_success", "min_distance_paper"),
                "relaxed": ("relaxed_success", "min_distance_merge")}
"""Per success rule: its column, and the column of its M2 (the minimum distance over the part of the episode
the rule's own episodes had: ``densesumo.episode``)."""


def _rule(rs: list[dict[str, str]], rule: str) -> dict[str, Any]:
    """One rule's rate, Wilson interval, M1 (time to merge) and M2 over its own successes."""
    col, m2col = RULE_COLUMNS[rule]
    if rule == "relaxed":
        rs = [r for r in rs if int(r["steps"]) >= RELAXED_MIN_STEPS]
    succ = [r for r in rs if _true(r.get(col, ""))]
    m1 = _mean_std([_f(r["time_to_merge"]) for r in succ])
    m2 = _mean_std([_f(r.get(m2col) or r["min_distance"]) for r in succ])
    n = len(rs)
    return {"rate": len(succ) / n if n else float("nan"), "ci95": list(wilson(len(succ), n)), "n": n,
            "successes": len(succ), "time_to_merge_s": {"mean": m1[0], "std": m1[1]},
            "min_distance_m": {"mean": m2[0], "std": m2[1]}}


def summarize(rows: list[dict[str, str]], ceilings: dict[str, dict] | None = None) -> dict[str, Any]:
    """Per (policy, cell): n, the four success rules with Wilson 95% intervals and their M1/M2, courtesy,
    failures, and the cell's dense-start ceiling on these seeds (``ceilings``: ``ceiling.json``'s cell id →
    ``measured`` / ``seeds`` / ``no_room`` / ``boxed_measured`` / ``boxed``): ``dense_start_ceiling`` (the
    share lost to the dense start), ``no_room_share`` (no room to merge), ``success_bound`` (1 − the share of
    either: the most a policy wins on these seeds, but for the few collided ones that steering while braking
    saves) and ``winnable_success_rate`` (strict success on the other seeds alone); ``boxed_share`` (boxed in
    by the lane-0 queue: a measured bound, docs/benchmark.md), ``reachable_share`` (outside all three) and
    ``reachable_success_rate`` (strict success on those), None where the boxed seeds were not measured.

    ``success_rate`` is the strict rule (the headline); ``paper_success_rate`` the paper's;
    ``authors_success_rate`` the authors' scoring; ``relaxed_success_rate`` the SGAN+MPC authors' (episodes
    of ≤ 5 steps dropped). ``rules`` has each rule's M1 and M2 over its own successes; the top-level M1/M2
    are the strict rule's.
    """
    groups: dict[tuple[str, str], list[dict[str, str]]] = defaultdict(list)
    for r in rows:
        groups[(r["policy"], r["cell"])].append(r)
    out: dict[str, Any] = {}
    for (policy, cell), rs in sorted(groups.items()):
        n = len(rs)
        rules = {rule: _rule(rs, rule) for rule in RULE_COLUMNS}
        succ = [r for r in rs if _true(r["strict_success"])]
        m1 = _mean_std([_f(r["time_to_success"]) for r in succ])
        decel = _mean_std([_f(r["max_yield_decel"]) for r in rs])
        yielders = _mean_std([_f(r["n_yielders"]) for r in rs])
        first = rs[0]
        ceiling = at_fault_winnable = no_room = bound = on_winnable = boxed = reachable = on_reachable = None
        if ceilings and cell in ceilings:
            lost = set(ceilings[cell]["seeds"])
            on_ceiling = [int(r["seed"]) in lost for r in rs]
            ceiling = sum(on_ceiling) / n
            if "no_room" in ceilings[cell]:  # a ceiling.json written before no_room existed lacks it
                cramped = set(ceilings[cell]["no_room"])
                no_room = sum(int(r["seed"]) in cramped for r in rs) / n
                bound, on_winnable = _outside(rs, lost | cramped)
                # the boxed-in seeds where they were measured for every seed here (an older file lacks them)
                measured = set(ceilings[cell].get("boxed_measured", ()))
                if all(int(r["seed"]) in measured for r in rs):
                    queued = set(ceilings[cell]["boxed"])
                    boxed = sum(int(r["seed"]) in queued for r in rs) / n
                    reachable, on_reachable = _outside(rs, lost | cramped | queued)
            # the ego at fault where braking in time would have saved it: what a policy (or a shield) answers for
            at_fault_winnable = sum(_true(r["ego_at_fault"]) and not c for r, c in zip(rs, on_ceiling, strict=True)) / n
        out.setdefault(policy, {})[cell] = {
            "experiment": first["experiment"], "drivers": first["drivers"],
            "n_vehicles": int(first["n_vehicles"]), "gap_min_m": float(first["gap_min_m"]),
            "lanes": int(first["lanes"]), "n": n,
            "success_rate": rules["strict"]["rate"], "success_ci95": rules["strict"]["ci95"],
            "paper_success_rate": rules["paper"]["rate"], "paper_success_ci95": rules["paper"]["ci95"],
            "authors_success_rate": rules["authors"]["rate"], "authors_success_ci95": rules["authors"]["ci95"],
            "relaxed_success_rate": rules["relaxed"]["rate"], "relaxed_n": rules["relaxed"]["n"],
            "rules": rules,
            "dense_start_ceiling": ceiling,
            "no_room_share": no_room,
            "success_bound": bound,
            "winnable_success_rate": on_winnable,
            "boxed_share": boxed,
            "reachable_share": reachable,
            "reachable_success_rate": on_reachable,
            "time_to_success_s": {"mean": m1[0], "std": m1[1]},
            "time_to_merge_s": rules["strict"]["time_to_merge_s"],
            "min_distance_m": rules["strict"]["min_distance_m"],
            "hard_brake_rate": sum(_true(r["hard_brake"]) for r in rs) / n,
            "at_fault_collision_rate": sum(_true(r["ego_at_fault"]) for r in rs) / n,
            "at_fault_winnable_rate": at_fault_winnable,
            "creep_rate": sum(map(row_creep, rs)) / n,
            "collision_classes": {c: sum(r["collision_class"] == c for r in rs) / n for c in COLLISION_CLASSES},
            "collisions_unclassified": sum(r["outcome"] == "collision" and not r["collision_class"] for r in rs),
            "shield_intervention_rate": _mean_std([_f(r["shield_intervention_rate"]) for r in rs])[0],
            "max_yield_decel_mps2": {"mean": decel[0], "std": decel[1]},
            "yielders": {"mean": yielders[0], "std": yielders[1]},
            "failures": {o: sum(r["outcome"] == o for r in rs) / n for o in FAILURES},
        }
    return out


def row_creep(row: dict[str, str]) -> bool:
    """Whether the episode of an ``episodes.csv`` row ended in a creep (``densesumo.fault.is_creep``; a row from before
    fault attribution: never)."""
    return is_creep(row.get("collision_class") or "", int(row.get("steps") or 0), bool(row.get("time_to_merge")))


def _pm(mean, std, digits=2) -> str:
    if mean is None:
        return "–"
    return f"{mean:.{digits}f}" + (f" ± {std:.{digits}f}" if std is not None else "")


RULE_NAMES = {"strict": "**strict**", "paper": "paper rule", "authors": "authors' scoring", "relaxed": "relaxed"}
PAPER_RULE = {"PPO": "authors", "MPC": "relaxed", "SGAN": "relaxed"}
"""The rule each of the paper's numbers was computed with: its RL agent by the authors' scoring
(HighwayTraffic ``tests/results.py``), its baselines by the baselines' rule (``julia/test/results.py``: merged,
episodes of ≤ 5 steps dropped — our relaxed rule)."""


def _rule_cell(r: dict[str, Any], headline: bool) -> str:
    rate = f"{100 * r['rate']:.1f}%"
    lo, hi = r["ci95"]
    m1, m2 = r["time_to_merge_s"], r["min_distance_m"]
    return (f"{f'**{rate}**' if headline else rate} [{100 * lo:.0f}–{100 * hi:.0f}] · "
            f"{_pm(m1['mean'], m1['std'])} s · {_pm(m2['mean'], m2['std'])} m")


def _outside(rs: list[dict[str, str]], seeds: set[int]) -> tuple[float, float | None]:
    """The share of the episodes ``rs`` whose seed is not in ``seeds``, and their strict success rate (None if none)."""
    rest = [r for r in rs if int(r["seed"]) not in seeds]
    return len(rest) / len(rs), (sum(_true(r["strict_success"]) for r in rest) / len(rest) if rest else None)


def tables_markdown(summary: dict[str, Any], policies: list[str]) -> str:
    """Tables II (E1) and III (E2): a row per success rule and drivers (rate [95 % interval] · M1 · M2 over the
    rule's successes), columns policies, the paper's numbers beside on the row of the rule they used; then
    the hard-brake episodes and the seeds' dense-start ceiling."""
    lines = []
    for exp, title in (("E1", "Table II — E1, no stop-and-go"), ("E2", "Table III — E2, stop-and-go")):
        cells = {}
        for p in policies:
            for s in summary.get(p, {}).values():
                if s["experiment"] == exp and s["n_vehicles"] == 60 and s["gap_min_m"] == 0.5:
                    cells[(p, s["drivers"])] = s
        if not cells:
            continue
        papers = [k[1] for k in PAPER if k[0] == exp]
        head = [*(policy_label(p) for p in policies), *papers]
        lines += [f"### {title} (3 lanes, N = 60, gap_min 0.5 m)", "",
                  "Each cell: success rate [95 % interval] · M1 time to merge · M2 minimum distance, over that "
                  "rule's successes.", "",
                  "| rule | drivers | " + " | ".join(head) + " |",
                  "|---|---|" + "---|" * len(head)]
        for metric in (*RULE_NAMES, "hard", "ceiling"):
            for d in DRIVERS:
                row = []
                for p in policies:
                    s = cells.get((p, d))
                    if s is None:
                        row.append("–")
                    elif metric == "hard":
                        row.append(f"{100 * s['hard_brake_rate']:.0f}%")
                    elif metric == "ceiling":
                        row.append(ceiling_cell(s))
                    else:
                        row.append(_rule_cell(s["rules"][metric], metric == "strict"))
                for pk in papers:
                    v = PAPER[(exp, pk)][d]
                    rule = PAPER_RULE[pk.split("(")[0].split("+")[0].strip()]
                    row.append(f"{v[0]}% · {_pm(v[1], v[2])} s · {_pm(v[3], v[4])} m" if metric == rule else "–")
                name = RULE_NAMES.get(metric) or {
                    "hard": f"hard-brake episodes (> {HARD_BRAKE_MPS2:g} m/s²)",
                    "ceiling": "dense-start ceiling of these seeds"}[metric]
                lines.append(f"| {name} | {d} | " + " | ".join(row) + " |")
        lines.append("")
    return "\n".join(lines)


def failure_markdown(summary: dict[str, Any], policies: list[str]) -> str:
    lines = ["| policy | cell | n | strict | paper | authors' | relaxed | ceiling | no room | boxed in | hard brake | "
             "yielders | " + " | ".join(FAILURES)
             + " | ego at fault | at fault on winnable seeds | shield interventions |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|" + "---|" * len(FAILURES) + "---|---|---|"]
    for p in policies:
        for cell, s in summary.get(p, {}).items():
            fails = " | ".join(f"{100 * s['failures'][o]:.0f}%" for o in FAILURES)
            y = s["yielders"]["mean"]
            lines.append(f"| {policy_label(p)} | {cell} | {s['n']} | {100 * s['success_rate']:.1f}% | "
                         f"{100 * s['paper_success_rate']:.1f}% | {100 * s['authors_success_rate']:.1f}% | "
                         f"{100 * s['relaxed_success_rate']:.1f}% | {_pct(s.get('dense_start_ceiling'))} | "
                         f"{_pct(s.get('no_room_share'))} | {_pct(s.get('boxed_share'), 1)} | "
                         f"{100 * s['hard_brake_rate']:.0f}% | {'–' if y is None else f'{y:.1f}'} | {fails} | "
                         f"{fault_cell(s)} | {_pct(s.get('at_fault_winnable_rate'), 1)} | "
                         f"{_pct(s['shield_intervention_rate'])} |")
    return "\n".join(lines)


def ceiling_cell(s: dict[str, Any]) -> str:
    """A cell's dense-start ceiling and no-room share, the share of its seeds outside both (winnable), and the
    boxed-in share and the share outside all three (reachable) where the folder has them."""
    c, room, bound = s.get("dense_start_ceiling"), s.get("no_room_share"), s.get("success_bound")
    if c is None:
        return "–"
    if bound is None:  # a ceiling.json written before no_room existed
        return f"{100 * c:.1f}% (≤ {100 * (1 - c):.1f}% winnable)"
    shares = f"{100 * bound:.1f}% winnable"
    if s.get("reachable_share") is not None:  # (a ceiling.json written before boxed existed lacks it)
        shares += f"; boxed in {100 * s['boxed_share']:.1f}%: {100 * s['reachable_share']:.1f}% reachable"
    return f"{100 * c:.1f}% + no room {100 * room:.1f}% ({shares})"


def _pct(v: float | None, digits: int = 0) -> str:
    return "–" if v is None else f"{100 * v:.{digits}f}%"


def fault_cell(s: dict[str, Any]) -> str:
    """At-fault collisions and the classes seen, or '?' for collisions recorded before fault attribution."""
    if s["collisions_unclassified"]:
        return "?"
    classes = ", ".join(f"{c} {100 * v:.0f}%" for c, v in s["collision_classes"].items() if v)
    return f"{100 * s['at_fault_collision_rate']:.0f}%" + (f" ({classes})" if classes else "")


def policy_label(policy: str) -> str:
    """A column label: ``PPO (paper-e1)`` for ``models/paper-e1/model.zip``, ``PPO (v2/paper-e1)`` for
    ``models/v2/paper-e1/model.zip``, ``PPO (calibrated-e1-s1 @ 1600000)`` for a run's checkpoint
    ``runs/calibrated-e1-s1/checkpoints/model_1600000_steps.zip``; ``PPO ensemble (paper-e1 + v3-e1-s1)`` for
    ``ppo-ensemble:models/paper-e1/model.zip+runs/v3-e1-s1/model.zip``."""
    if policy.startswith("ppo-ensemble:"):
        members = policy[len("ppo-ensemble:"):].split("+")
        return f"PPO ensemble ({' + '.join(_model_label(Path(p)) for p in members)})"
    for prefix, name in (("ppo:", "PPO"), ("ppo-mode:", "PPO-mode")):
        if policy.startswith(prefix):
            return f"{name} ({_model_label(Path(policy[len(prefix):]))})"
    return policy


def _model_label(path: Path) -> str:
    """A model's short name: the run and steps of a checkpoint, the shelf of a shelved model, else its folder."""
    if path.parent.name == "checkpoints":
        steps = path.stem.removeprefix("model_").removesuffix("_steps")
        return f"{path.parent.parent.name} @ {steps}"
    if len(path.parts) > 3 and path.parts[0] == "models":  # models/v2/paper-e1/model.zip: a shelved one
        return "/".join(path.parts[1:-1])
    return path.parent.name or path.stem


HEATMAP_RULES = (("success_rate", "strict", ""), ("paper_success_rate", "paper", "_paper"),
                 ("authors_success_rate", "authors' scoring", "_authors"),
                 ("relaxed_success_rate", "relaxed", "_relaxed"))
"""(summary key, rule, file suffix) of the Fig. 4 figures: ``heatmap_E1.png`` is the strict rule."""


def heatmaps(summary: dict[str, Any], policies: list[str], out_dir: Path) -> list[Path]:
    """Fig. 4: success % over N × gap_min, a panel per policy, one figure each for E1 and E2 and for each
    success rule (``HEATMAP_RULES``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for (key, rule, suffix), exp in ((r, e) for r in HEATMAP_RULES for e in ("E1", "E2")):
        grids = {}
        for p in policies:
            g = np.full((len(HEATMAP_N), len(HEATMAP_GAPS)), np.nan)
            for s in summary.get(p, {}).values():
                if s["experiment"] == exp and s["drivers"] == "mixed" and s["n_vehicles"] in HEATMAP_N \
                        and s["gap_min_m"] in HEATMAP_GAPS:
                    g[HEATMAP_N.index(s["n_vehicles"]), HEATMAP_GAPS.index(s["gap_min_m"])] = 100 * s[key]
            if np.isfinite(g).sum() >= 2:
                grids[p] = g
        if not grids:
            continue
        fig, axes = plt.subplots(1, len(grids), figsize=(4.4 * len(grids) + 1.0, 4.2), squeeze=False,
                                 constrained_layout=True)
        for ax, (p, g) in zip(axes[0], grids.items(), strict=True):
            im = ax.imshow(g, origin="lower", cmap="viridis", vmin=0, vmax=100, aspect="auto")
            for i in range(g.shape[0]):
                for j in range(g.shape[1]):
                    if np.isfinite(g[i, j]):
                        ax.text(j, i, f"{g[i, j]:.0f}", ha="center", va="center",
                                color="white" if g[i, j] < 60 else "black", fontsize=8)
            ax.set_xticks(range(len(HEATMAP_GAPS)), [f"{v:g}" for v in HEATMAP_GAPS])
            ax.set_yticks(range(len(HEATMAP_N)), [str(v) for v in HEATMAP_N])
            ax.set_xlabel("min. gap between cars (m)")
            ax.set_ylabel("number of cars")
            ax.set_title(policy_label(p), fontsize=9)
        fig.colorbar(im, ax=axes[0].tolist(), label="success %")
        fig.suptitle(f"{exp}: success rate ({rule} rule), mixed drivers "
                     f"({'stop-and-go' if exp == 'E2' else 'no stop-and-go'})")
        path = out_dir / f"heatmap_{exp}{suffix}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def scene_renders(cells, out_dir: Path, seed: int) -> list[Path]:
    """Example initial scenes (Fig. 3), one per distinct experiment × drivers."""
    from PIL import Image

    from densesumo.env import DenseMergeEnv

    paths, seen = [], set()
    for cell in cells:
        key = (cell.experiment, cell.drivers)
        if key in seen or len(seen) >= 6:
            continue
        seen.add(key)
        env = DenseMergeEnv(render_mode="rgb_array", **cell.env_kwargs())
        try:
            env.reset(seed=seed)
            img = env.render()
        finally:
            env.close()
        path = out_dir / f"scene_{cell.experiment}_{cell.drivers}.png"
        Image.fromarray(img).save(path)
        paths.append(path)
    return paths


def write_report(out_dir: Path, rows: list[dict[str, str]], policies: list[str], cells, meta: dict,
                 render_seed: int | None, beyond: int = 0, ceilings: dict[str, dict] | None = None) -> dict[str, Any]:
    summary = summarize(rows, ceilings)
    write_text(out_dir / "summary.json", json.dumps(summary, indent=2))
    figs = heatmaps(summary, policies, out_dir)
    scenes = scene_renders(cells, out_dir, render_seed) if render_seed is not None else []
    md = ["# densesumo evaluation report", "",
          f"Policies: {', '.join(f'`{p}`' for p in policies)}. Episodes: {len(rows)}. "
          f"Commit `{meta.get('git_commit', '?')}`, SUMO {meta.get('packages', {}).get('eclipse-sumo', '?')}.",
          "",
          "Every rule is decided from one run (docs/benchmark.md, \"Episode end and success rules\"): an episode "
          "runs until the strict rule ends it, a failure, or the 80 s cap. **strict** (the headline) — 5 s "
          "aligned (|offset| ≤ 0.5 m, |heading| ≤ 10°) with the whole body inside the target lane, no failure "
          "before; **paper** — 5 s with the centre in the target lane, no failure before (it counts an ego parked "
          "diagonally across the line); **authors' scoring** — the centre reached the target lane and the "
          "episode lasted 10 more steps (HighwayTraffic `tests/results.py`, what the paper's RL numbers were "
          "computed with); **relaxed** — the centre reached the target lane before any failure (the baselines' "
          "rule; episodes of ≤ 5 steps dropped). M1 = time to merge (the first step the ego's centre is in the "
          "target lane), M2 = minimum 3-circle distance (up to the rule's own end of the episode), each over "
          "that rule's successes, mean ± std. Brackets: Wilson 95% interval. The dense-start ceiling: the share "
          "of these seeds where braking as hard as jerk control allows from t = 0 still collides "
          "(`densesumo.ceiling`: nearly always lost; steering while braking saves a few), and beside it the seeds "
          "whose ego starts too close to the lane end to merge even on an empty road (no room: lost to every "
          "policy); \"winnable\" is the share outside both. Hard-brake "
          f"episodes: a driver yielding to the ego braked harder than {HARD_BRAKE_MPS2:g} m/s². Ego at fault "
          "(docs/benchmark.md, \"Safety shield and fault attribution\"; nuPlan's classes): "
          "front collisions, collisions with a stopped vehicle, side collisions while the ego spans two lanes; "
          "not at fault: rear-ended, the ego stopped, a side collision within its own lane; \"on winnable "
          "seeds\": those outside the dense-start ceiling, where braking in time would have saved the ego. "
          "The paper's numbers (its Tables II and III) are in the columns marked (paper), on the row of the "
          "rule they were computed with: the authors' scoring for PPO, relaxed for MPC and SGAN+MPC.", "",
          *([f"{beyond} further rows on disk are for seeds beyond the requested episode count and are not "
             "included here.", ""] if beyond else []),
          tables_markdown(summary, policies), "## Every cell", "", failure_markdown(summary, policies), ""]
    for f in figs:
        md += [f"![{f.stem}]({f.name})", ""]
    for s in scenes:
        md += [f"![{s.stem}]({s.name})", ""]
    write_text(out_dir / "report.md", "\n".join(md))
    return summary
