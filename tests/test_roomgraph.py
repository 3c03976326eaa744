"""The room graph (rooms, doors, openings) against the synthetic scene's true doors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from indoornav.evaluation import two_room_plan
from indoornav.floorplan import FloorPlan, render_preview
from indoornav.roomgraph import door_hops, load_room_graph, room_graph, room_path, save_room_graph


def test_two_rooms_one_door():
    plan = two_room_plan()
    g = room_graph(plan, radius=0.18)
    assert [r["name"] for r in g["rooms"]] == ["office_1", "office_2"]
    assert len(g["edges"]) == 1 and sorted(g["edges"][0]["rooms"]) == ["office_1", "office_2"]
    assert g["edges"][0]["width_m"] == pytest.approx(1.2, abs=0.06)  # the doorway y in (2.4, 3.6)
    assert g["doors"][0]["center"] == pytest.approx([4.0, 3.0], abs=0.05)
    for r in g["rooms"]:
        assert r["area_m2"] == pytest.approx(3.7 * 5.6, rel=0.03)  # 0.2 m outer walls, 0.2 m divider
        assert 1 <= len(r["view_points"]) <= 5
        for x, y in r["view_points"]:
            assert plan.room_at(np.array([x]), np.array([y]))[0] == r["id"]
            assert 0.38 <= x <= 7.62 and 0.38 <= y <= 5.62 and abs(x - 4.0) >= 0.28  # >= radius from walls
    assert door_hops(g, "office_1") == {"office_1": 0, "office_2": 1}
    assert room_path(g, "office_2", "office_1") == ["office_2", "office_1"]
    assert room_path(g, "office_2", "kitchen_1") is None
    with pytest.raises(KeyError, match="kitchen_1"):
        door_hops(g, "kitchen_1")


def test_an_opening_without_a_door_joins_rooms():
    plan = two_room_plan()
    plan.doors = np.zeros(plan.shape, bool)  # the doorway without a door: an opening
    g = room_graph(plan)
    assert len(g["edges"]) == 1 and g["edges"][0]["doors"] == [] and g["edges"][0]["opening_m"] >= 1.0
    plan2 = two_room_plan()
    plan2.free[:, 78:82] = False  # a wall where the door was (x = 3.9..4.1 m): no edge
    plan2.doors[:] = False
    assert room_graph(plan2)["edges"] == []


def test_room_graph_of_a_scanned_floor_matches_the_true_doors(small_area_files, tmp_path):
    """From the floor plan built from the sampled points: every true door joins its two rooms
    and its width is within 0.15 m of the true one; other edges are openings between rooms."""
    plan, area = small_area_files["plan"], small_area_files["area"]
    g = room_graph(plan, radius=0.18)
    edges = {tuple(sorted(e["rooms"])): e for e in g["edges"]}
    assert area.doors, "the small area has no doors: the test checks nothing"
    for d in area.doors:
        e = edges.get(tuple(sorted(d.rooms)))
        assert e is not None, d
        assert e["doors"] and abs(e["width_m"] - d.width) <= 0.15, (d, e)
    true_pairs = {tuple(sorted(d.rooms)) for d in area.doors}
    for pair, e in edges.items():
        if pair not in true_pairs:
            assert not e["doors"] and e["opening_m"] >= 0.5, e
    names = {r.name for r in area.rooms}
    assert {r["name"] for r in g["rooms"]} <= names
    hops = door_hops(g, g["rooms"][0]["name"])
    assert len(hops) == len(g["rooms"])  # one connected floor
    save_room_graph(g, tmp_path / "room_graph.json")
    assert load_room_graph(tmp_path / "room_graph.json") == json.loads(json.dumps(g))
    img = render_preview(plan, 2, graph=g)
    assert img.shape[:2] == (plan.shape[0] * 2, plan.shape[1] * 2)
    assert not np.array_equal(img, render_preview(plan, 2))  # the graph is drawn


def test_room_graph_without_rooms_is_empty():
    plan = FloorPlan(free=np.ones((20, 20), bool), resolution=0.1, origin=(0.0, 0.0))
    g = room_graph(plan)
    assert g["rooms"] == [] and g["edges"] == [] and g["doors"] == []
