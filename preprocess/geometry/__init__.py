"""Geometry: two-view relations (``two_view``: F and E from poses, epipolar and Sampson distances, pose from E),
descriptor matching of a pair (``matching``), the normalized 8-point RANSAC (``ransac``), rectified stereo
points (``stereo``) and trajectory alignment and errors (``trajectory``)."""
