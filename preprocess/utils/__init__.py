"""Infrastructure shared by ``preprocess`` and ``train``: errors, logging and CLI entry (``errors``), the HDF5
files' layout and atomic writing (``h5io``), and code versions from the import graph (``code_version``)."""
