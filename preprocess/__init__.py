"""Offline geometric preprocessing for DeepMatchVO-style training, in layers (imports point down only):

- ``preprocess.utils``: infrastructure shared with ``train`` (errors and logging, the HDF5 layout, code versions);
- ``preprocess.data``: data sources (the manifest, the KITTI and embedded readers, the embedded renderer);
- ``preprocess.geometry``: two-view geometry, descriptor matching, RANSAC, stereo, trajectory alignment;
- ``preprocess.stages``: the workflow's stages, one module each, each a ``main()`` and a ``cli()``
  (validate, features, match_pairs, weak_poses, build_cache, summary); a stage never imports another stage.
"""

__version__ = "0.1.0"
