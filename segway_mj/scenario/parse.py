"""A raw scenario table (parsed TOML, overrides applied) into a validated :class:`Scenario`,
table by table: each table's reader is its own module's."""

from __future__ import annotations

from typing import Any

from segway_mj.scenario.controller import read_controller
from segway_mj.scenario.disturbance import read_disturbances
from segway_mj.scenario.expect import expect_of, read_expect
from segway_mj.scenario.header import _TOP, read_header
from segway_mj.scenario.motor import _only_planar, _parse_motor
from segway_mj.scenario.plant import read_initial, read_plant
from segway_mj.scenario.reader import _Reader
from segway_mj.scenario.record import Scenario
from segway_mj.scenario.reference import _parse_reference
from segway_mj.scenario.sensing import _parse_sensing
from segway_mj.scenario.world import _parse_world

TOP_KEYS = (
    "name",
    "description",
    "tags",
    *_TOP,
    "initial",
    "plant",
    "controller",
    "disturbance",
    "expect",
    "sensors",
    "estimator",
    "motor",
    "world",
    "reference",
)
"""A scenario file's top-level keys and tables."""


def _parse(raw: dict[str, Any], source: str, text: str) -> Scenario:
    """The scenario ``raw`` describes, each table read and checked in the file's order of
    dependence (the first bad key found is the error: ``file:line: key: rule``)."""
    rd = _Reader(source, text)
    rd.known(raw, "", TOP_KEYS)
    head = read_header(rd, raw)
    initial = read_initial(rd, raw.get("initial"))
    model, plant = read_plant(rd, raw.get("plant"))
    controller = read_controller(rd, raw.get("controller"), initial)
    disturbances = read_disturbances(rd, raw.get("disturbance", []), head.duration)
    ex, bounds = read_expect(rd, raw.get("expect"))
    reference = _parse_reference(rd, raw.get("reference"), head.duration)
    expect = expect_of(rd, ex, bounds, reference)
    motor = _parse_motor(rd, raw.get("motor"), plant)
    sensing = _parse_sensing(rd, raw, head.timestep)
    world = _parse_world(rd, raw, model, head.duration, plant)
    if world.is3d:
        _only_planar(rd, motor)
    return Scenario(
        name=head.name,
        description=head.description,
        tags=head.tags,
        duration=head.duration,
        timestep=head.timestep,
        control_period=head.control_period,
        initial=initial,
        plant=plant,
        controller=controller,
        disturbances=disturbances,
        expect=expect,
        source=source,
        text=text,
        **sensing,
        motor=motor,
        world=world,
        reference=reference,
    )
