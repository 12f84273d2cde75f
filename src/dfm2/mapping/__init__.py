"""Mapping (paper §IV-A): sparse semantic voxels, hazard instances and occupancy.

* :class:`SemanticVoxelMap` — hotspot points with their language features and
  per-library-entry scores, hashed into bounded sparse voxels;
  :meth:`SemanticVoxelMap.hazard_instances` splits matched voxels into
  :class:`HazardInstance` blobs.
* :class:`OccupancyMap` — log-odds occupancy from depth images with lazy
  nearest-obstacle distance queries for the planner.

See docs/mapping.md for hashing, memory per voxel, eviction and the occupancy model.
"""

from dfm2.mapping.instances import HazardInstance, voxel_components
from dfm2.mapping.occupancy import OccupancyMap, OccupancyMapConfig
from dfm2.mapping.semantic_config import SemanticVoxelMapConfig, SemanticVoxels, VoxelMatches
from dfm2.mapping.semantic_voxels import SemanticVoxelMap
from dfm2.mapping.voxel_keys import pack_keys, unpack_keys, voxel_coords
from dfm2.mapping.voxel_store import EVICTION_POLICIES

__all__ = [
    "EVICTION_POLICIES",
    "HazardInstance",
    "OccupancyMap",
    "OccupancyMapConfig",
    "SemanticVoxelMap",
    "SemanticVoxelMapConfig",
    "SemanticVoxels",
    "VoxelMatches",
    "pack_keys",
    "unpack_keys",
    "voxel_components",
    "voxel_coords",
]
