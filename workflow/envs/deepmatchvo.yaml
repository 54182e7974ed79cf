# Software of every rule, for `snakemake --use-conda` (the README's venv is the tested way; this file
# documents the same stack). The rules run `python -m ...` from the repository root, so the project's own
# packages come from the working tree and only their dependencies are installed here (pyproject.toml's ranges,
# pinned to the versions the README lists as tested).
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - torch==2.13.0
      - numpy==2.4.6
      - opencv-contrib-python-headless==5.1.0.95
      - pycolmap==4.2.1
      - h5py==3.16.0
      - pyyaml>=6,<7
      - jsonschema==4.26.0
      - tqdm>=4.66,<5
      - matplotlib>=3.8,<4
