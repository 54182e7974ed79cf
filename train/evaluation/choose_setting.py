"""Choose a variant's setting on the validation sequences: each candidate run (the same variant, one value of
its own weight each) is scored on its validation evaluations, and the best one on the selection metric is
written out. The ablation (``snakemake ablation``) then trains that setting with every seed and scores it on
the test sequences, once: a test sequence never takes part in the choice.

    python -m train.evaluation.choose_setting --variant pairwise_matching --metric snippet_ate \
        --candidate pairwise_matching@w_geo=0.01 VAL_EVAL.json [VAL_EVAL.json ...] \
        --candidate pairwise_matching@w_geo=0.1 VAL_EVAL.json [...] --out choice.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from preprocess.utils.errors import DataError, cli_entry
from preprocess.utils.outputs import check_output_path, write_text_atomic

from .report import read_json
from .report_claims import SUMMARY_COLS, run_summary


def score_candidate(evals: dict, metric: str) -> float:
    """The selection metric of one run over its validation evaluations (sequence -> evaluation JSON), as the
    ablation report pools the test sequences (``report.run_summary``)."""
    value = run_summary(evals, "trained")[metric]
    if value is None:
        raise DataError(", ".join(evals), f"{SUMMARY_COLS[metric][0]} is not measured on these validation sequences")
    return value


def choose(variant: str, metric: str, candidates: dict[str, dict]) -> dict:
    """The best candidate (run name -> its validation evaluations) on ``metric``; ties go to the first listed.
    Returns the choice: the variant, the metric and its direction, every candidate's score and the chosen run."""
    if not candidates:
        raise DataError(variant, "no candidate runs to choose from")
    name, _, direction = SUMMARY_COLS[metric]
    scores = [
        dict(run=run, value=score_candidate(evals, metric), sequences=sorted(evals))
        for run, evals in candidates.items()
    ]
    pick = (min if direction == "lower" else max)(scores, key=lambda c: c["value"])
    return dict(
        variant=variant, metric=metric, metric_name=name, better=direction, candidates=scores, chosen=pick["run"]
    )


@cli_entry
def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--variant", required=True, help="the variant whose setting is chosen")
    p.add_argument("--metric", default="snippet_ate", choices=list(SUMMARY_COLS), help="selection metric")
    p.add_argument(
        "--candidate",
        nargs="+",
        action="append",
        required=True,
        metavar="RUN EVAL",
        help="a candidate run's name, then its evaluation JSON files on the validation sequences",
    )
    p.add_argument("--out", type=Path, required=True, help="choice JSON to write (inside results/)")
    a = p.parse_args(argv)
    check_output_path(a.out)
    candidates = {}
    for run, *files in a.candidate:
        if not files:
            p.error(f"--candidate {run}: no validation evaluation files")
        candidates[run] = {Path(f).stem: read_json(Path(f)) for f in files}
    choice = choose(a.variant, a.metric, candidates)
    write_text_atomic(a.out, json.dumps(choice, indent=1) + "\n")
    for c in choice["candidates"]:
        mark = "  <- chosen" if c["run"] == choice["chosen"] else ""
        print(f"{c['run']}: {choice['metric_name']} {c['value']:.4f} on {', '.join(c['sequences'])}{mark}")


if __name__ == "__main__":
    main()
