"""The ablation's part of the report: runs grouped over seeds (mean ± std), the paper's claims each with its 95 %
interval and verdict, and the settings chosen on validation."""

from __future__ import annotations

import numpy as np

from ..options import VARIANTS
from .report_tables import (
    CONSTANT_DEPTH,
    INITIAL,
    TABLE1_KEY,
    constant_key,
    first_run_per_dataset,
    mean_depth,
    snippet_ate_of,
)
from .seed_statistics import verdict, welch_interval

# ablation column -> (heading, decimals, which side is better)
SUMMARY_COLS = {
    "abs_rel": ("Abs Rel", 3, "lower"),
    "a1": ("δ<1.25", 3, "higher"),
    "snippet_ate": ("snippet ATE (m)", 4, "lower"),
    "full_median": ("full: median (m)", 3, "lower"),
}


CLAIMS = [
    ("(a) the mask helps", "baseline_mask", "baseline_nomask", ("abs_rel", "snippet_ate")),
    ("(b) Pairwise-Matching beats the baseline", "pairwise_matching", "baseline_mask", ("abs_rel", "snippet_ate")),
    ("(c) Pairwise-Matching beats Prior-Weak-Pose", "pairwise_matching", "prior_weak_pose", ("abs_rel", "snippet_ate")),
    (
        "(c) Pairwise-Matching beats Direct-Weak-Pose (no pose network: depth only)",
        "pairwise_matching",
        "direct_weak_pose",
        ("abs_rel",),
    ),
]


def run_summary(ev: dict, which: str) -> dict:
    """A run's ablation numbers on the test sequences (None where not measured): Abs Rel and δ<1.25 at Table
    I's protocol (image-weighted), the snippet ATE over every window (``snippet_ate_of``; metres, window-weighted
    mean) and the full trajectory's median error (metres, mean over the sequences)."""
    depth = mean_depth(ev, which, TABLE1_KEY)
    poses = [e[which] for e in ev.values() if "full_trajectory" in e.get(which, {})]
    ates = [snippet_ate_of(p) for p in poses]
    snippets = sum(a["snippets"] for a in ates)
    return dict(
        abs_rel=None if depth is None else depth["abs_rel"],
        a1=None if depth is None else depth["a1"],
        snippet_ate=sum(a["mean"] * a["snippets"] for a in ates) / snippets if ates else None,
        full_median=float(np.mean([p["full_trajectory"]["median"] for p in poses])) if poses else None,
    )


def seed_stats(values) -> dict | None:
    """mean, std over seeds (ddof=1; None with one value) and n of the measured values; None if none is."""
    v = [x for x in values if x is not None]
    if not v:
        return None
    return dict(mean=float(np.mean(v)), std=float(np.std(v, ddof=1)) if len(v) > 1 else None, n=len(v))


def seed_groups(runs, evals, which="trained") -> dict:
    """(dataset, run name without ``@seed=N``) -> dict(runs, seeds, ``seed_stats`` of each summary column, and
    ``values``: each column's measured values, one per seed)."""
    members = {}
    for r in runs:
        members.setdefault((r["dataset"], r["group"]), []).append(r)
    out = {}
    for key, rs in members.items():
        per = [run_summary(evals[r["path"]], which) for r in rs]
        values = {c: [p[c] for p in per if p[c] is not None] for c in SUMMARY_COLS}
        out[key] = dict(
            runs=rs, seeds=[r["seed"] for r in rs], values=values, **{c: seed_stats(values[c]) for c in SUMMARY_COLS}
        )
    return out


def format_stat(s: dict | None, digits: int) -> str:
    if s is None:
        return "not measured"
    if s["std"] is None:
        return f"{s['mean']:.{digits}f} (n=1, no std)"
    return f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f}"


def seed_tables(runs, evals) -> list[str]:
    """The grouped table (mean ± std over seeds, trained and initial networks, the constant depth) and the
    per-seed rows."""
    cols = " | ".join(name for name, _, _ in SUMMARY_COLS.values())
    lines = [f"| runs (seeds pooled) | dataset | n | seeds | {cols} |", "|" + "---|" * (4 + len(SUMMARY_COLS))]
    for which, suffix in (("trained", ""), ("untrained", f" {INITIAL}")):
        for (dataset, group), g in seed_groups(runs, evals, which).items():
            lines.append(
                f"| {group}{suffix} | {dataset} | {len(g['runs'])} | {', '.join(map(str, g['seeds']))} | "
                + " | ".join(format_stat(g[c], d) for c, (_, d, _) in SUMMARY_COLS.items())
                + " |"
            )
    for dataset, r in first_run_per_dataset(runs).items():
        m = mean_depth(evals[r["path"]], "trained", constant_key(TABLE1_KEY))
        if m is not None:
            cells = [f"{m[c]:.{d}f}" if c in m else "-" for c, (_, d, _) in SUMMARY_COLS.items()]
            lines.append(f"| {CONSTANT_DEPTH} | {dataset} | - | - | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Per seed:",
        "",
        f"| run | dataset | seed | steps | device | {cols} |",
        "|" + "---|" * (5 + len(SUMMARY_COLS)),
    ]
    for r in runs:
        s = run_summary(evals[r["path"]], "trained")
        cells = ["not measured" if s[c] is None else f"{s[c]:.{d}f}" for c, (_, d, _) in SUMMARY_COLS.items()]
        lines.append(
            f"| {r['run']} | {r['dataset']} | {r['seed']} | {r['steps']} | {r['device']} | " + " | ".join(cells) + " |"
        )
    return lines


def compare(better: dict | None, other: dict | None, metric: str) -> dict:
    """One claim on one metric: ``better``'s seeds against ``other``'s (``seed_groups`` entries). difference =
    mean(better) - mean(other), metric units, with its 95 % interval over seeds (Welch's) and the verdict:
    holds, does not hold or inconclusive (``seed_statistics.verdict``); not measured where a group lacks it."""
    a, b = (better or {}).get("values", {}).get(metric), (other or {}).get("values", {}).get(metric)
    if not a or not b:
        return dict(verdict="not measured", difference=None, interval=None, n=None)
    interval = welch_interval(a, b)
    return dict(
        verdict=verdict(interval, SUMMARY_COLS[metric][2] == "lower"),
        difference=float(np.mean(a) - np.mean(b)),
        interval=interval,
        n=(len(a), len(b)),
    )


def claim_verdict(rows) -> str:
    """A claim over its metrics: does not hold if it fails on one, holds if it holds on all, not measured if a
    metric is not, else inconclusive."""
    verdicts = [r["verdict"] for r in rows]
    if "does not hold" in verdicts:
        return "does not hold"
    if all(v == "holds" for v in verdicts):
        return "holds"
    return "not measured" if "not measured" in verdicts else "inconclusive"


def default_block() -> list:
    """One block whose variants are the runs of the variants' plain names (each variant at its own settings)."""
    return [dict(name="runs", groups={v: v for v in VARIANTS})]


def claims_section(runs, evals, blocks=None) -> list[str]:
    """The paper's claims checked on the seed groups of each dataset, per block (``blocks``: a list of dict(name,
    groups: variant -> run name without @seed=N; default: the plain variant names)); every word follows from
    the numbers."""
    groups = seed_groups(runs, evals)
    lines = [
        "Each claim compares the claimed-better variant with the other on the test sequences (Abs Rel at Table "
        "I's depth protocol, the snippet ATE over every window): difference = claimed-better minus other, in the "
        "metric's units, with its 95 % interval over seeds (Welch's t interval: the seeds of each variant are "
        "independent runs, unequal variances). Verdict: **holds** where the whole interval lies on the "
        "claimed-better side of zero, **does not hold** where it lies on the other side, **inconclusive** where "
        "it contains zero or a variant has a single seed.",
        "",
        "| block | claim | dataset | claimed better vs other | metric | difference | 95 % interval | n | verdict |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    summary = []
    for block in blocks or default_block():
        for dataset in dict.fromkeys(r["dataset"] for r in runs):
            for claim, better, other, metrics in CLAIMS:
                gb, go = block["groups"].get(better), block["groups"].get(other)
                rows = [compare(groups.get((dataset, gb)), groups.get((dataset, go)), m) for m in metrics]
                details = []
                for metric, c in zip(metrics, rows):
                    name, digits, _ = SUMMARY_COLS[metric]
                    head = f"| {block['name']} | {claim} | {dataset} | {gb} vs {go} | {name}"
                    if c["difference"] is None:
                        details.append(f"{name}: {c['verdict']}")
                        lines.append(f"{head} | - | - | - | {c['verdict']} |")
                        continue
                    diff, n = f"{c['difference']:+.{digits}f}", f"{c['n'][0]} vs {c['n'][1]}"
                    i = c["interval"]
                    ci = "no interval (one seed)" if i is None else f"[{i['low']:+.{digits}f}, {i['high']:+.{digits}f}]"
                    details.append(f"{name}: {c['verdict']}, {diff} {ci}")
                    lines.append(f"{head} | {diff} | {ci} | {n} | {c['verdict']} |")
                summary.append(
                    f"- {block['name']}, {claim} ({dataset}): **{claim_verdict(rows)}** ({'; '.join(details)})."
                )
    return lines + [""] + summary


def selection_section(choices) -> list[str]:
    """Each swept variant's trials on the validation sequences and the setting chosen (choose_setting's files)."""
    lines = [
        "Each variant's own weight was chosen on the validation sequences alone (seed 0), before any test "
        "sequence was scored; the test figures above are of the chosen settings.",
        "",
        "| variant | trial | validation sequences | metric | value | chosen |",
        "|---|---|---|---|---|---|",
    ]
    for c in choices:
        digits = SUMMARY_COLS[c["metric"]][1]
        for t in c["candidates"]:
            lines.append(
                f"| {c['variant']} | {t['run']} | {', '.join(t['sequences'])} | {c['metric_name']} | "
                f"{t['value']:.{digits}f} | {'**yes**' if t['run'] == c['chosen'] else ''} |"
            )
    return lines
