"""Snakemake adapter for the rules `floorplan` and `floorplan_preview`."""

from pathlib import Path

from indoornav.floorplan import FloorPlan, make_floorplan, save_preview
from indoornav.logs import setup_logging
from indoornav.roomgraph import load_room_graph

setup_logging(snakemake.log[0])
if snakemake.rule == "floorplan_preview":
    save_preview(FloorPlan.load(Path(snakemake.input.yaml).parent), snakemake.output[0], scale=int(snakemake.params.scale),
                 graph=load_room_graph(snakemake.input.graph))
else:
    make_floorplan(
        snakemake.input.points,
        snakemake.input.rooms,
        Path(snakemake.output.yaml).parent,
        snakemake.params.floorplan,
        snakemake.params.robot_height,
        robot_radius=snakemake.params.robot_radius,
    )
