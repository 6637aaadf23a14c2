"""Point-cloud encoders. :class:`SphericalEncoder` is SDP's SE(3)-equivariant spherical encoder (EquiformerV2-style).

Pieces, each with a plain definition beside it (functions) or in :mod:`sdp.encoders.reference` (modules, the test
oracles): :func:`farthest_point_sampling`, :func:`knn` (geometric sampling and graphs),
:class:`SO2Linear` (edge-frame SO(2) convolution), :class:`SO2GraphAttention`, :class:`EncoderBlock`.
Presets: :data:`ENCODER_PRESETS` (``"paper"``, ``"cpu-small"``), :func:`encoder_preset`, :data:`PRESET_N_POINTS`.
"""

from ._attention import SO2GraphAttention
from ._block import EncoderBlock, FeedForward
from ._edge_frame import edge_frame_wigner, edge_frame_wigner_reference, from_edge_frame, to_edge_frame
from ._presets import ENCODER_PRESETS, PRESET_N_POINTS, encoder_preset
from ._radial import GaussianRBF, RadialMLP
from ._sampling import farthest_point_sampling, farthest_point_sampling_reference, gather_points, knn, knn_reference
from ._so2_linear import SO2Linear, m_major_index, packed_degrees
from ._spherical_encoder import SphericalEncoder

__all__ = [
    "SphericalEncoder",
    "ENCODER_PRESETS",
    "encoder_preset",
    "PRESET_N_POINTS",
    "EncoderBlock",
    "FeedForward",
    "SO2GraphAttention",
    "SO2Linear",
    "m_major_index",
    "packed_degrees",
    "edge_frame_wigner",
    "edge_frame_wigner_reference",
    "to_edge_frame",
    "from_edge_frame",
    "GaussianRBF",
    "RadialMLP",
    "farthest_point_sampling",
    "farthest_point_sampling_reference",
    "knn",
    "knn_reference",
    "gather_points",
]
