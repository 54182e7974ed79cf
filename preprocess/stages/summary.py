"""Per-sequence matching summary: ``matches_summary.tsv`` (one row per pair) and a PNG with the inlier
matches of a few pairs and the inlier count along the sequence."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from preprocess.data.datasets import resolve_sequence
from preprocess.data.sequence import read_image
from preprocess.utils import h5io
from preprocess.utils.conf import merge_conf, parse_conf_json
from preprocess.utils.errors import cli_entry, get_logger, sequence_parser
from preprocess.utils.outputs import atomic_output, check_output_paths


def summary_rows(matches_h5) -> list[dict]:
    rows = []
    with h5io.open_cache(matches_h5, "matches") as f:
        for lo, hi in h5io.pair_keys(f):
            p = h5io.read_pair(f, lo, hi)
            n, k = len(p["matches"]), int(p["inliers"].sum())
            med = float(np.median(p["sampson"][p["inliers"]])) if k else float("nan")
            rows.append(
                dict(
                    pair=f"{lo}/{hi}",
                    putative=n,
                    inliers=k,
                    inlier_ratio=k / n if n else 0.0,
                    median_sampson_px=med,
                    verified=bool(p["verified"]),
                    reason=p["reason"],
                )
            )
    return rows


def write_tsv(rows, path) -> None:
    with atomic_output(path) as tmp, open(tmp, "w", encoding="utf-8") as f:
        f.write("pair\tputative\tinliers\tinlier_ratio\tmedian_sampson_px\tverified\treason\n")
        for r in rows:
            f.write(
                f"{r['pair']}\t{r['putative']}\t{r['inliers']}\t{r['inlier_ratio']:.4f}\t"
                f"{r['median_sampson_px']:.4f}\t{int(r['verified'])}\t{r['reason']}\n"
            )


def write_png(rows, seq, features_h5, matches_h5, path, pairs_to_draw: int = 3) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chosen = [rows[int(k)] for k in np.linspace(0, len(rows) - 1, min(pairs_to_draw, len(rows)))] if rows else []
    fig, axes = plt.subplots(len(chosen) + 1, 1, figsize=(12, 3.2 * (len(chosen) + 1)), squeeze=False)
    index = {fid: k for k, fid in enumerate(seq.frame_ids)}
    rng = np.random.default_rng(0)
    with h5io.open_cache(features_h5, "features") as ff, h5io.open_cache(matches_h5, "matches") as fm:
        for ax, r in zip(axes[:-1, 0], chosen):
            lo, hi = r["pair"].split("/")
            p = h5io.read_pair(fm, lo, hi)
            ka = h5io.read_frame_features(ff, lo, ("keypoints",))["keypoints"]
            kb = h5io.read_frame_features(ff, hi, ("keypoints",))["keypoints"]
            ia, ib = (
                read_image(seq.image_paths[index[lo]], gray=True),
                read_image(seq.image_paths[index[hi]], gray=True),
            )
            h = ia.shape[0]
            ax.imshow(np.vstack([ia, ib]), cmap="gray")
            m = p["matches"][p["inliers"]]
            if len(m):
                m = m[rng.choice(len(m), min(150, len(m)), replace=False)]
                for a, b in m:
                    ax.plot([ka[a, 0], kb[b, 0]], [ka[a, 1], kb[b, 1] + h], "-", lw=0.6, color=plt.cm.hsv(rng.random()))
            ax.set_title(f"{r['pair']}: {r['inliers']} inliers of {r['putative']} putative (150 drawn)")
            ax.axis("off")
        ax = axes[-1, 0]
        x = np.arange(len(rows))
        ax.plot(x, [r["putative"] for r in rows], label="putative (ratio + mutual)")
        ax.plot(x, [r["inliers"] for r in rows], label="F inliers")
        bad = [k for k, r in enumerate(rows) if not r["verified"]]
        if bad:
            ax.plot(bad, [rows[k]["inliers"] for k in bad], "rx", label="unverified")
        ax.set_xlabel("pair index along the sequence")
        ax.set_ylabel("matches")
        ax.legend()
        ax.set_title(f"{seq.dataset}/{seq.name}: matches per pair")
    fig.tight_layout()
    with atomic_output(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=80)
    plt.close(fig)


DEFAULT_CONF = dict(pairs_to_draw=3)


def main(conf, manifest_path, dataset, sequence, features_h5, matches_h5, tsv, png) -> list[dict]:
    """The per-pair table (tsv) and a figure of the match counts with the first pairs drawn (png)."""
    conf = merge_conf(DEFAULT_CONF, conf, "summary")
    _, seq = resolve_sequence(manifest_path, dataset, sequence)
    rows = summary_rows(matches_h5)
    write_tsv(rows, tsv)
    write_png(rows, seq, features_h5, matches_h5, png, conf["pairs_to_draw"])
    ok = [r for r in rows if r["verified"]]
    get_logger().info(
        "%d pairs, %d verified, median inliers %s",
        len(rows),
        len(ok),
        int(np.median([r["inliers"] for r in ok])) if ok else "-",
    )
    return rows


@cli_entry
def cli(argv=None):
    p = sequence_parser(__doc__)
    p.add_argument("--features", type=Path, required=True, help="features.h5")
    p.add_argument("--matches", type=Path, required=True, help="matches.h5")
    p.add_argument("--tsv", type=Path, required=True, help="summary table to write")
    p.add_argument("--png", type=Path, required=True, help="summary figure to write")
    p.add_argument("--conf", default="{}", help="settings as JSON (keys of DEFAULT_CONF: pairs_to_draw)")
    a = p.parse_args(argv)
    check_output_paths(a.tsv, a.png)
    main(
        parse_conf_json(a.conf),
        manifest_path=a.manifest,
        dataset=a.dataset,
        sequence=a.sequence,
        features_h5=a.features,
        matches_h5=a.matches,
        tsv=a.tsv,
        png=a.png,
    )


if __name__ == "__main__":
    cli()
