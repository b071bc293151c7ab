"""The plant loop, one for the three worlds (``sim run``, ``proc_control run --sim``, ``sim hil``).

Every plant tick: take the latest thrust (zero-order hold), step the plant over one tick, emit the sensors due at
this tick and the true state (topic key ``sim_truth``). What differs between the worlds is only who calls
:meth:`PlantLoop.tick` (a SimClock timer, a WallClock timer, the HIL simulator thread) and where the thrust comes
from (the node's exact ``thrust_command`` through :meth:`PlantLoop.on_thrust`, or the thrust the emulated thruster
board decodes from RS-485 bytes, given to ``tick``). :func:`build_plant` is the one place where the plant and its
seeding are made: the scenario seed's first child for the disturbances, the second for the sensor noise, so a
seed gives the same sea in every world.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from proc_control.config import VehicleConfig
from proc_control.messages import Bus, TopicMap
from proc_control.messages.bus import Subscription
from proc_control.model import VehicleModel
from sim.disturbances import disturbances_from_settings
from sim.noise import noise_from_settings
from sim.plant import Plant
from sim.plant_effects import Actuators
from sim.scenario import Scenario
from sim.sensors import EmulatedSensors
from sim.targets import PingerEmulator, VisionEmulator
from sim.truth import initial_state, truth_classes, truth_message, wrench_message

#: Topic keys the plant loop publishes (with its sensors): with ``proc_control run --transport ros1 --sim`` they go out
#: on ROS 1 under their SONIA names instead of coming in, so a ``rosbag record -a`` of a live run holds them.
EMITTED_TOPICS = ('imu', 'dvl', 'depth', 'sim_truth', 'sim_disturbance', 'ping', 'vision_target')


class SimulationError(RuntimeError):
    """The closed loop could not be built or did not run to the end (named part and time)."""


def plant_model(cfg: VehicleConfig, scenario: Scenario) -> VehicleModel:
    """The plant's model: the vehicle's physics with the scenario's ``plant.physics`` overlay (the controller
    keeps the vehicle file)."""
    return VehicleModel.from_physics(scenario.plant.plant_physics(cfg.physics))


def build_plant(cfg: VehicleConfig, scenario: Scenario, model: VehicleModel) -> tuple[Plant, Any]:
    """(Plant, noise model or None) of the scenario on the vehicle ``cfg``, seeded from ``scenario.seed``;
    ``model`` from :func:`plant_model`."""
    physics = scenario.plant.plant_physics(cfg.physics)
    seeds = np.random.SeedSequence(scenario.seed).spawn(2)
    disturbances = (
        disturbances_from_settings(scenario.disturbances, physics, seeds[0]) if scenario.disturbances_enabled else None
    )
    noise = noise_from_settings(scenario.noise, scenario.rates, seeds[1]) if scenario.noise_enabled else None
    plant = Plant(
        model,
        physics,
        initial_state(scenario, model),
        disturbances=disturbances,
        current_ned=np.array(scenario.current_ned, dtype=float),
        bounded_buoyancy=True,
    )
    return plant, noise


def effects_rng(scenario: Scenario) -> np.random.Generator:
    """The generator of the scenario's ``plant.sensors`` effects: the seed's third child, so the noise and the
    disturbances of a seed stay the same with or without them (every world draws them alike)."""
    return np.random.default_rng(np.random.SeedSequence(scenario.seed).spawn(3)[2])


class PlantLoop:
    """The plant, its emulated sensors (``emit_sensors``; HIL emits bytes itself) and the truth publisher on ``bus``.

    ``strict``: a thrust command that is not n finite values raises SimulationError (simulated time: a bug to
    report); otherwise it is counted in ``rejected_commands`` and the plant keeps the last valid command (live).
    ``thrust_from_pwm``: the thrust given to ``tick`` already went through PWM and the T-200 tables (HIL's board):
    plant.thrusters.pwm (and its battery sag) is not applied twice; lag and faults still are.
    """

    def __init__(
        self,
        cfg: VehicleConfig,
        scenario: Scenario,
        bus: Bus,
        topics: TopicMap,
        *,
        model: VehicleModel | None = None,
        emit_sensors: bool = True,
        strict: bool = True,
        thrust_from_pwm: bool = False,
    ) -> None:
        self.cfg = cfg
        self.scenario = scenario
        self.bus = bus
        self.topics = topics
        self.strict = strict
        self.model = model if model is not None else plant_model(cfg, scenario)
        self.plant, self.noise = build_plant(cfg, scenario, self.model)
        rates = scenario.rates
        self.dt = 1.0 / rates.plant
        path = scenario.plant.thrusters
        if thrust_from_pwm:  # HIL: the emulated board already turns the node's PWM into T-200 thrust
            path = dataclasses.replace(path, pwm=False)
        self.actuators = Actuators(cfg, path, scenario.duration, self.dt) if path.active else None
        self.sensors: EmulatedSensors | None = None
        if emit_sensors:
            dividers = (rates.divider('imu'), rates.divider('dvl'), rates.divider('depth'))
            effects = scenario.plant.sensors
            # the effects' own generator (third child of the seed): the noise and disturbances stay as they were
            rng = effects_rng(scenario) if effects.active else None
            self.sensors = EmulatedSensors(cfg, bus, topics, dividers, self.dt, self.noise, effects, rng)
        # the alignment mode's targets (sim.targets), each with its own generator: the rest of the run is unchanged
        self.targets: list[Any] = []
        streams = np.random.SeedSequence(scenario.seed).spawn(5)
        if scenario.pinger is not None:
            rng = np.random.default_rng(streams[3])
            self.targets.append(PingerEmulator(scenario.pinger, bus, topics, rng))
        if scenario.vision_target is not None:
            rng = np.random.default_rng(streams[4])
            self.targets.append(VisionEmulator(scenario.vision_target, cfg.align, bus, topics, rng))
        self._truth_div = rates.divider('truth')
        self._truth = bus.advertise(topics.name('sim_truth'), topics['sim_truth'].typename)
        self._truth_cls = truth_classes(bus.types)
        self._disturbance = None
        if self.plant.disturbances is not None:  # τ_E at the truth rate: the seed's figures 21–22 draw it
            spec = topics['sim_disturbance']
            self._disturbance = bus.advertise(spec.name, spec.typename)
        self.u = np.zeros(cfg.n_thrusters)
        self.thrust_commands = 0
        self.rejected_commands = 0
        self.ticks = 0
        self.x = self.plant.state  # true state after the last tick
        self.x_prev: np.ndarray | None = None  # ... and one tick before (None before the second tick)

    def subscribe_thrust(self, queue_size: int | None = None) -> Subscription:
        """Take the node's exact thrust (topic key ``thrust_command``, N, unrounded)."""
        spec = self.topics['thrust_command']
        return self.bus.subscribe(spec.name, spec.typename, self.on_thrust, queue_size)

    def on_thrust(self, msg: Any) -> None:
        u = np.array(msg.data, dtype=float)
        if u.shape != self.u.shape or not np.all(np.isfinite(u)):
            if self.strict:
                raise SimulationError(
                    f't={self.bus.clock.now():.3f} s: thrust command {u.tolist()} is not {self.u.size} finite N'
                )
            self.rejected_commands += 1
            return
        self.u = u
        self.thrust_commands += 1

    def tick(self, t: float, u: np.ndarray | None = None) -> np.ndarray:
        """One plant tick at time ``t`` (s) with thrust ``u`` (default: the last command); returns the true state."""
        k = self.ticks
        self.ticks += 1
        if k > 0:
            command = self.u if u is None else u
            if self.actuators is not None:  # the run's own time: (k - 1) ticks since the start
                command = self.actuators.step(command, (k - 1) * self.dt)
            self.plant.advance(command, self.dt)
        xs = self.plant.values()
        if not all(map(math.isfinite, xs)):  # plain floats: cheaper than numpy's isfinite on 13 values
            raise SimulationError(f't={t:.3f} s: the plant state is not finite: {xs}')
        x = np.array(xs)
        x_prev = self.x if k > 0 else None
        if self.sensors is not None:
            self.sensors.tick(k, t, x, x_prev)
        for target in self.targets:
            target.tick(t, x)
        if k % self._truth_div == 0:
            self._truth.publish(truth_message(self._truth_cls, t, x))
            if self._disturbance is not None:
                self._disturbance.publish(wrench_message(self._truth_cls, t, self.plant.last_disturbance))
        self.x_prev, self.x = x_prev, x
        return x
