"""Shared fixtures: the protocol and scenarios loaded once, a virtual CAN bus pair, the lockstep loop.

Fast tier: ``pytest -m "not slow"`` (``slow``: closed-loop runs of several simulated seconds).
"""
from __future__ import annotations

import functools
import itertools
from typing import Callable, NamedTuple

import can
import pytest

from hil_runtime.canio.protocol import Protocol
from hil_runtime.config.scenario import load_scenario

_channels = itertools.count()


@functools.lru_cache(maxsize=None)
def _netns_reason() -> str | None:
    from netns import netns_available       # tests/netns.py: creates a namespace once to see that it works
    return netns_available()


@pytest.fixture(autouse=True)
def _skip_netns_without_a_namespace(request):
    """A test marked ``netns`` is skipped, with the reason, where no private network namespace can be made."""
    if request.node.get_closest_marker("netns") is not None and (reason := _netns_reason()):
        pytest.skip(reason)


@pytest.fixture(scope="session")
def protocol() -> Protocol:
    """The repository's DBC, parsed once per test session."""
    return Protocol.load()


@functools.lru_cache(maxsize=None)
def _scenario(name: str, overrides: tuple):
    return load_scenario(name, **dict(overrides))


@pytest.fixture(scope="session")
def scenario() -> Callable:
    """``scenario("mu_step", duration_s=1.0)``: a scenario by name, loaded once per name and overrides
    (scenarios are frozen dataclasses, so sharing one is safe)."""
    return lambda name, **overrides: _scenario(name, tuple(sorted(overrides.items())))


class BusPair(NamedTuple):
    sim: can.BusABC                 # the simulated ECU's end
    runtime: can.BusABC             # the runtime's end
    channel: str                    # open more ends with can.Bus(interface="virtual", channel=...)


@pytest.fixture
def virtual_bus_pair():
    """Two ends of a fresh python-can virtual bus (a channel no other test uses); shut down afterwards."""
    channel = f"pair-{next(_channels)}"
    with can.Bus(interface="virtual", channel=channel) as sim_bus, \
            can.Bus(interface="virtual", channel=channel) as rt_bus:
        yield BusPair(sim_bus, rt_bus, channel)


def run_lockstep_ticks(sim, rt, rt_bus, ticks, *, before_rx: Callable | None = None,
                       frames: Callable | None = None) -> None:
    """Drive both nodes in one process, tick by tick: ``sim.begin_tick(k)``, ``before_rx(k)``, the runtime
    handles every frame waiting on ``rt_bus`` (as ``frames(k, list) -> list`` passes them), ``sim.end_tick(k)``."""
    for k in ticks:
        sim.begin_tick(k)
        if before_rx is not None:
            before_rx(k)
        got = []
        while (m := rt_bus.recv(0.0)) is not None:
            got.append(m)
        for m in (frames(k, got) if frames is not None else got):
            rt.handle(m)
        sim.end_tick(k)


@pytest.fixture
def lockstep_run() -> Callable:
    """The lockstep loop of the closed-loop tests (see run_lockstep_ticks)."""
    return run_lockstep_ticks
