"""cass: category-level 6D object pose and size estimation from RGB-D images (CASS, CVPR 2020)."""

__version__ = "0.1.0"
