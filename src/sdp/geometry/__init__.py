"""Geometry, the bottom floor: rotation conversions (:mod:`.rotations`, NumPy float64), point-cloud operations
(:mod:`.pointcloud`: back-projection, cropping, plane removal, farthest point sampling) and the torch rotation helpers
of the policies (:mod:`.poses`: equivariant projection onto SO(3), the 13-number pose layout).

Imports nothing else of ``sdp``; every other package may import it.
"""
