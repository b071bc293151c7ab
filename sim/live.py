"""The simulator in wall time: the plant and the emulated sensors as timers on a live bus.

``attach_live(cfg, bus, scenario, seed)`` is what ``python -m proc_control run --sim SCENARIO`` plugs into its bus:
the scenario's plant (bounded buoyancy, disturbances, current) steps every 1/rates.plant s of the bus's clock with
the node's exact thrust (topic key ``thrust_command``), the sensors of sim.sensors publish their messages at their
rates, the true state goes on ``sim_truth``, and the scenario's events are sent as the runner sends them (start
pose and kill switch released, then the mode, then the waypoints), at their times after the attachment. Everything
runs in the bus's executor thread, so the plant, the sensors and the node never race. Same plant, seeds and sensor
emulation as ``sim run``; what differs is the clock.

The plant and its tick are sim.loop's (shared with sim run and sim hil); the events are sim.runner's.
"""

from __future__ import annotations

from collections.abc import Callable

from proc_control.config import VehicleConfig
from proc_control.messages import Bus, TopicMap
from sim.loop import EMITTED_TOPICS, PlantLoop
from sim.runner import scenario_problem, schedule_events, topic_map
from sim.scenario import Scenario, load_scenario
from sim.truth import initial_state

__all__ = ['EMITTED_TOPICS', 'LiveError', 'LivePlant', 'attach_live']


class LiveError(ValueError):
    """The scenario cannot run live on this vehicle (named)."""


class LivePlant:
    """The plant, its sensors and the scenario's events on ``bus`` (see the module docstring). ``close()`` stops
    them; ``ticks`` counts plant steps, ``thrust_commands`` the thrust messages received."""

    def __init__(self, cfg: VehicleConfig, bus: Bus, scenario: Scenario, topics: TopicMap | None = None) -> None:
        problem = scenario_problem(cfg, scenario)
        if problem:
            raise LiveError(problem)
        self.cfg = cfg
        self.bus = bus
        self.scenario = scenario
        self.topics = topics = topics or topic_map(cfg)
        self.loop = PlantLoop(cfg, scenario, bus, topics, strict=False)
        self.model, self.dt = self.loop.model, self.loop.dt
        self._sub = self.loop.subscribe_thrust(queue_size=100)
        clock = bus.clock
        self.t0 = t0 = clock.now()
        self._timers = [clock.add_timer(self.dt, self.loop.tick, start=t0)]
        self._timers += schedule_events(bus, topics, cfg, scenario, initial_state(scenario, self.model), t0)

    @property
    def ticks(self) -> int:
        return self.loop.ticks

    @property
    def thrust_commands(self) -> int:
        return self.loop.thrust_commands

    @property
    def rejected_commands(self) -> int:
        return self.loop.rejected_commands

    def close(self) -> None:
        for timer in self._timers:
            timer.cancel()
        self._sub.close()


def attach_live(cfg: VehicleConfig, bus: Bus, scenario_name: str, seed: int | None = None) -> Callable[[], None]:
    """Attach the scenario's plant and sensors to ``bus`` (its clock drives them); returns the function that
    detaches them. ``seed`` replaces the scenario's own."""
    scenario = load_scenario(scenario_name).with_options(seed=seed)
    return LivePlant(cfg, bus, scenario).close
