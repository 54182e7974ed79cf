"""Data sources: the data manifest (``manifest``), the sequence readers for KITTI odometry, KITTI raw and the
embedded layout (``datasets``, ``kitti``), and the renderer of the embedded default dataset (``synthetic``)."""
