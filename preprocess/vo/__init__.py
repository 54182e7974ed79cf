"""Monocular visual-odometry front end of the ``mono`` weak poses: feature tracks from the verified pairwise
matches (``tracks``), a windowed bundle adjustment (``bundle_adjustment``) and the keyframe tracker that uses
them (``monocular``)."""
