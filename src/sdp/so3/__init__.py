"""Building blocks on spherical Fourier features ``(..., C, (L+1)**2)`` in e3nn's real basis.

Layers: :class:`SO3Linear`, :class:`SO3RMSNorm`, :class:`S2Activation`, :class:`SeparableS2Activation`,
:class:`GatedActivation`, :class:`SphericalFiLM`, :class:`SphericalConv1d` (+ down/up-sampling),
:class:`TimestepEmbedding`. Geometry: :func:`wigner_D`, :func:`rand_rotation`, :func:`edge_rotation`. Checks:
:func:`sdp.so3.testing.assert_equivariant`. Fast paths: ``forward_cm`` methods on the coefficient-major layout
``(K, ..., C)`` (:func:`to_coeff_major`, :func:`from_coeff_major`), each equal to the layer's ``forward``; the test
oracles both equal are in :mod:`sdp.so3.reference`.
Degree-1 only: the vector-neuron layers of :mod:`sdp.so3.vector_neurons` on ``(..., C, 3)`` (not re-exported here).
"""

from ._activation import ACTIVATIONS, GatedActivation, S2Activation, SeparableS2Activation, make_activation
from ._autocast import compute_dtype, full_precision
from ._coeff_major import cached, degree_matmul, from_coeff_major, recording, to_coeff_major
from ._film import SphericalFiLM, spherical_film, spherical_film_cm
from ._layout import (
    add_to_degree0,
    block_norms,
    degree_block,
    degree_of_coeff,
    degree_slice,
    embed_scalars,
    embed_vectors,
    lmax_from_coeffs,
    num_coeffs,
    order_of_coeff,
)
from ._linear import SO3Linear
from ._norm import SO3RMSNorm
from ._recompute import recompute
from ._s2grid import s2_grid_matrices
from ._temporal import SphericalConv1d, SphericalDownsample1d, SphericalUpsample1d
from ._time_embedding import TimestepEmbedding, sinusoidal_embedding
from ._wigner import edge_rotation, rand_rotation, rotate_features, wigner_D, wigner_D_blocks, wigner_D_reference

__all__ = [
    "ACTIVATIONS",
    "GatedActivation",
    "S2Activation",
    "SeparableS2Activation",
    "make_activation",
    "recompute",
    "compute_dtype",
    "full_precision",
    "SphericalFiLM",
    "spherical_film",
    "spherical_film_cm",
    "to_coeff_major",
    "from_coeff_major",
    "recording",
    "cached",
    "degree_matmul",
    "add_to_degree0",
    "block_norms",
    "degree_block",
    "degree_of_coeff",
    "degree_slice",
    "embed_scalars",
    "embed_vectors",
    "lmax_from_coeffs",
    "num_coeffs",
    "order_of_coeff",
    "SO3Linear",
    "SO3RMSNorm",
    "s2_grid_matrices",
    "SphericalConv1d",
    "SphericalDownsample1d",
    "SphericalUpsample1d",
    "TimestepEmbedding",
    "sinusoidal_embedding",
    "edge_rotation",
    "rand_rotation",
    "rotate_features",
    "wigner_D",
    "wigner_D_blocks",
    "wigner_D_reference",
]
