"""The SpectRL language: regions, specifications, abstract graphs and their semantics."""

from .errors import SpecError
from .graph import AbstractGraph, Edge, Vertex, compile_graph
from .hull import convex_hull
from .regions import (EVERYTHING, NOTHING, Ball, Box, Complement, Everything, Halfspace,
                      Intersection, Named, Nothing, Polytope, Region, Union, region_from_dict)
from .semantics import (graph_satisfies, graph_value, reference_value, spec_satisfies,
                        spec_value)
from .spec import Achieve, Choose, Ensuring, Seq, Spec, alw, choose, ev, seq
from .text import parse, parse_predicate, regions_of, to_text

__all__ = [
    "SpecError", "AbstractGraph", "Edge", "Vertex", "compile_graph", "convex_hull",
    "EVERYTHING", "NOTHING", "Ball", "Box", "Complement", "Everything", "Halfspace",
    "Intersection", "Named", "Nothing", "Polytope", "Region", "Union", "region_from_dict",
    "graph_satisfies", "graph_value", "reference_value", "spec_satisfies", "spec_value",
    "Achieve", "Choose", "Ensuring", "Seq", "Spec", "alw", "choose", "ev", "seq",
    "parse", "parse_predicate", "regions_of", "to_text",
]
