"""Running many rollouts: vmapped, chunked batches split over devices (one compile for all), the
JAX runtime settings and the persistent compile cache.
"""
