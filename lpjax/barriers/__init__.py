"""Control barrier functions over a point cloud: the nearest-point barrier and its derivatives
(analytic and the released code's quadratic fit), the composite barriers (soft-min, one row per
obstacle) and barriers on a ray sensor's cloud.
"""
