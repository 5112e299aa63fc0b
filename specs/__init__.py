"""The SpectRL language: regions, specifications, abstract graphs and their semantics."""

from .errors import SpecError
from .hull import convex_hull
from .regions import (EVERYTHING, NOTHING, Ball, Box, Complement, Everything, Halfspace,
                      Intersection, Named, Nothing, Polytope, Region, Union, region_from_dict)

__all__ = [
    "SpecError", "convex_hull", "EVERYTHING", "NOTHING", "Ball", "Box", "Complement",
    "Everything", "Halfspace", "Intersection", "Named", "Nothing", "Polytope", "Region",
    "Union", "region_from_dict",
]
