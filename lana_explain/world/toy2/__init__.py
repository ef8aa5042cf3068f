"""Toy houses v2, the embedded default world (`load_world("toy")`): houses whose language and views need
real skill.

One generation package holds everything a toy world v2 is made of, in import order:

    catalog.py   room types, furniture with colours / materials / sizes, surfaces, clutter
    houses.py    floor plans (straight, L, two corridors; open plan; landings and stairs), viewpoints,
                 navigation graph, regions                      (uses world.graph, world.scene)
    views.py     36-view features without a room-type direction (uses world.panorama)
    language.py  paths and instructions, every phrase true of the house, with step alignment
                 (uses data.episodes)
    world.py     the World with its splits                      (uses world.world, data.r4r)

Layering: house generation and instruction generation sit together here, inside `world/`, and depend
only downwards (world.graph / scene / panorama / features / world, data.episodes / r4r, errors).
Nothing in `data/` imports this package (the v1 generator's world -> data -> world cycle is gone with it).
"""
from __future__ import annotations

from .houses import House, ViewpointInfo, generate_house
from .language import analyse_route, describe_route, make_episodes, sample_paths
from .views import compute_view_features, concept_vectors
from .world import toy2_house, toy2_world

__all__ = ["House", "ViewpointInfo", "generate_house", "analyse_route", "describe_route", "make_episodes",
           "sample_paths", "compute_view_features", "concept_vectors", "toy2_house", "toy2_world"]
