"""The CRTS I slab track on subgrade: geometry, materials, mesh presets, the model builder, probes.

    from warptrack.track import build_track_model
    model, info = build_track_model(preset="coarse", device="cpu")
"""

from .geometry import TrackGeometry
from .materials import TrackMaterials, ca_mortar_material, track_materials
from .mesh import PRESETS, MeshCheck, MeshPreset, build_track_mesh, check_element_size, refine_preset
from .model import TrackInfo, TrackOptions, build_track_builder, build_track_model, track_hex_count
from .probes import ca_mortar_profile, paper_probe, probe_point

__all__ = [
    "TrackGeometry", "TrackMaterials", "ca_mortar_material", "track_materials", "PRESETS", "MeshCheck",
    "MeshPreset", "refine_preset", "build_track_mesh", "check_element_size", "TrackInfo", "TrackOptions",
    "build_track_builder", "build_track_model", "track_hex_count", "ca_mortar_profile", "paper_probe",
    "probe_point",
]
