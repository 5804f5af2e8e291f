"""Object shapes for the data engine: procedural instances, imported meshes, surface samples.

- :func:`make_shape` / :func:`instance_seeds`: procedural instances of the six NOCS
  categories and of scene distractors, by ``(category, seed)``, with disjoint seed ranges
  per split (:mod:`cass.shapes.registry`).
- :func:`load_mesh`, :func:`load_shapenet`, :class:`ModelDirectory`: users' own models and
  ShapeNet, normalised into the canonical frame at metric size (:mod:`.importer`,
  :mod:`.library`).
- :func:`sample_points`, :func:`farthest_point_sampling`, :func:`canonical_clouds`: the
  canonical point clouds that train the CASS VAE (:mod:`.sampling`).
- :func:`write_mesh`, :func:`write_cloud`, :func:`contact_sheet`: export and quick looks.

All shapes are :class:`Shape` records: y up, centred on the tight box, metres.
"""

from cass.shapes.export import write_cloud, write_mesh
from cass.shapes.importer import load_mesh, load_shapenet, shapenet_model_ids
from cass.shapes.library import ModelDirectory, ProceduralSource
from cass.shapes.mesh import PART_BODY, PART_HANDLE, Shape
from cass.shapes.preview import contact_sheet, render_preview
from cass.shapes.registry import (
    SEEDS_PER_SPLIT,
    SHAPE_CATEGORIES,
    SPLITS,
    instance_seeds,
    make_shape,
    make_shapes,
    split_of_seed,
)
from cass.shapes.sampling import (
    canonical_clouds,
    farthest_point_sampling,
    sample_points,
    sample_surface,
)

__all__ = [
    "Shape",
    "PART_BODY",
    "PART_HANDLE",
    "SHAPE_CATEGORIES",
    "SPLITS",
    "SEEDS_PER_SPLIT",
    "make_shape",
    "make_shapes",
    "instance_seeds",
    "split_of_seed",
    "load_mesh",
    "load_shapenet",
    "shapenet_model_ids",
    "ModelDirectory",
    "ProceduralSource",
    "sample_surface",
    "sample_points",
    "farthest_point_sampling",
    "canonical_clouds",
    "write_mesh",
    "write_cloud",
    "render_preview",
    "contact_sheet",
]
