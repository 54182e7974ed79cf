"""Print every preprocessing stage's default settings (the one place they are defined), as YAML in the layout of
``workflow/config.yaml``, whose sections hold only overrides of these.

    python -m preprocess.defaults
"""

from __future__ import annotations

import yaml


def all_defaults() -> dict:
    from preprocess.geometry import matching
    from preprocess.stages import build_cache, features, summary, weak_poses

    return dict(
        features=dict(features.DEFAULT_CONF),
        matching=dict(snippet_length=matching.PAIR_CONF["snippet_length"], **matching.DEFAULT_CONF),
        ransac=dict(matching.PAIR_CONF["ransac"]),
        summary=dict(summary.DEFAULT_CONF),
        weak_poses={k: v for k, v in weak_poses.DEFAULT_CONF.items() if k != "source"},
        cache={k: v for k, v in build_cache.DEFAULT_CONF.items() if k != "snippet_length"},
    )


def main() -> None:
    print(yaml.safe_dump(all_defaults(), sort_keys=False), end="")


if __name__ == "__main__":
    main()
