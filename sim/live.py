"""The simulator in wall time: the plant and the emulated sensors as timers on a live bus.

``attach_live(cfg, bus, scenario, seed)`` is what ``python -m proc_control run --sim SCENARIO`` plugs into its bus:
the scenario's plant (bounded buoyancy, disturbances, current) steps every 1/rates.plant s of the bus's clock with
the node's exact thrust (topic key ``thrust_command``), the sensors of sim.sensors publish their messages at their
rates, the true state goes on ``sim_truth``, and the scenario's events are sent as the runner sends them (start
pose and kill switch released, then the mode, then the waypoints), at their times after the attachment. Everything
runs in the bus's executor thread, so the plant, the sensors and the node never race. Same plant, seeds and sensor
emulation as ``sim run``; what differs is the clock.

``make_plant`` is shared with the hardware-in-the-loop harness (sim.hil); the events and the truth message are
sim.runner's.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from proc_control.config import VehicleConfig
from proc_control.messages import Bus, TopicMap
from proc_control.model import VehicleModel
from sim.runner import initial_state, schedule_events, topic_map, truth_classes, truth_message
from sim.scenario import Scenario, load_scenario
from sim.sensors import EmulatedSensors


class LiveError(ValueError):
    """The scenario cannot run live on this vehicle (named)."""


def make_plant(cfg: VehicleConfig, scenario: Scenario, model: VehicleModel) -> tuple[Any, Any]:
    """(Plant, noise model or None) of the scenario, with the runner's seeding: the scenario seed's first child
    for the disturbances, the second for the sensor noise (so a seed gives the same sea as ``sim run``)."""
    from sim.disturbances import disturbances_from_settings
    from sim.noise import noise_from_settings
    from sim.plant import Plant

    seeds = np.random.SeedSequence(scenario.seed).spawn(2)
    disturbances = (
        disturbances_from_settings(scenario.disturbances, cfg.physics, seeds[0])
        if scenario.disturbances_enabled
        else None
    )
    noise = noise_from_settings(scenario.noise, scenario.rates, seeds[1]) if scenario.noise_enabled else None
    plant = Plant(
        model,
        cfg.physics,
        initial_state(scenario, model),
        disturbances=disturbances,
        current_ned=np.array(scenario.current_ned, dtype=float),
        bounded_buoyancy=True,
    )
    return plant, noise


class LivePlant:
    """The plant, its sensors and the scenario's events on ``bus`` (see the module docstring). ``close()`` stops
    them; ``ticks`` counts plant steps, ``thrust_commands`` the thrust messages received."""

    def __init__(self, cfg: VehicleConfig, bus: Bus, scenario: Scenario, topics: TopicMap | None = None) -> None:
        if scenario.mode not in cfg.modes:
            raise LiveError(
                f'{scenario.source}: mode {scenario.mode} is not in {cfg.source} (modes {sorted(cfg.modes)})'
            )
        self.cfg = cfg
        self.bus = bus
        self.scenario = scenario
        self.topics = topics = topics or topic_map(cfg)
        self.model = VehicleModel.from_physics(cfg.physics)
        self.plant, noise = make_plant(cfg, scenario, self.model)
        rates = scenario.rates
        self.dt = 1.0 / rates.plant
        dividers = (rates.divider('imu'), rates.divider('dvl'), rates.divider('depth'))
        self.sensors = EmulatedSensors(cfg, bus, topics, dividers, self.dt, noise)
        self._truth_div = rates.divider('truth')
        self._truth = bus.advertise(topics.name('sim_truth'), topics['sim_truth'].typename)
        self._truth_cls = truth_classes(bus.types)
        self.u = np.zeros(cfg.n_thrusters)
        self.thrust_commands = 0
        self.rejected_commands = 0
        self.ticks = 0
        self._x_prev: np.ndarray | None = None
        spec = topics['thrust_command']
        self._sub = bus.subscribe(spec.name, spec.typename, self._on_thrust)
        clock = bus.clock
        self.t0 = t0 = clock.now()
        self._timers = [clock.add_timer(self.dt, self._tick, start=t0)]
        self._timers += schedule_events(bus, topics, cfg, scenario, initial_state(scenario, self.model), t0)

    def _on_thrust(self, msg: Any) -> None:
        u = np.array(msg.data, dtype=float)
        if u.shape != self.u.shape or not np.all(np.isfinite(u)):
            self.rejected_commands += 1  # the plant keeps the last valid command
            return
        self.u = u
        self.thrust_commands += 1

    def _tick(self, t: float) -> None:
        k = self.ticks
        self.ticks += 1
        if k > 0:
            self.plant.step(self.u, self.dt)
        x = self.plant.state
        self.sensors.tick(k, t, x, self._x_prev)
        if k % self._truth_div == 0:
            self._truth.publish(truth_message(self._truth_cls, t, x))
        self._x_prev = x

    def close(self) -> None:
        for timer in self._timers:
            timer.cancel()
        self._sub.close()


def attach_live(cfg: VehicleConfig, bus: Bus, scenario_name: str, seed: int | None = None) -> Callable[[], None]:
    """Attach the scenario's plant and sensors to ``bus`` (its clock drives them); returns the function that
    detaches them. ``seed`` replaces the scenario's own."""
    scenario = load_scenario(scenario_name).with_options(seed=seed)
    return LivePlant(cfg, bus, scenario).close
