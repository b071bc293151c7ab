"""The closed-loop check of system identification (issue 16): does the identified file fly better than the file?

On one hidden plant (a scenario overlay, default ``identification_truth``, sim/overlays/): run the pool plan
(scenario ``identification``) and record it, identify a vehicle overlay from the bag (``bag_tools identify``), then
fly a scenario (default ``simulation1``) on the same hidden plant three times: with the unmodified vehicle file as
the controller's model, with the identified one, and with the plant's true constants (the best a model can be).
``python scripts/identification_closed_loop.py`` prints the three. The overlay names its plant's own vehicle file
(``plant.vehicle``), so the three flights fly one plant whatever file the controller has.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from proc_control.config import VehicleConfig, load_vehicle
from sim.metrics import ERROR_METRICS
from sim.runner import run_scenario
from sim.scenario import load_scenario, scenario_overrides

TRUTH = 'identification_truth'  # the shipped hidden plant (sim/overlays/identification_truth.yaml)
COMPARED = (*ERROR_METRICS, 'target_reached')  # what the closed-loop comparison reports per flown file


@dataclass(frozen=True)
class Flight:
    """One closed-loop run of the comparison: which controller file flew, and its metrics."""

    vehicle: str
    metrics: dict[str, Any]

    def row(self) -> dict[str, Any]:
        return {'vehicle': self.vehicle, **{k: self.metrics.get(k) for k in COMPARED}}


def record_session(
    out: Path, vehicle: str = 'auv8', overlay: str = TRUTH, duration: float | None = None, seed: int | None = None
) -> Path:
    """``sim run identification`` on the hidden plant ``overlay``, with the sensor noise on; returns the bag."""
    cfg = load_vehicle(vehicle)
    scenario = load_scenario('identification', scenario_overrides([overlay], [])).with_options(
        duration=duration, seed=seed
    )
    out.mkdir(parents=True, exist_ok=True)
    result = run_scenario(cfg, scenario, out / 'identification.bag')
    assert result.bag is not None
    return result.bag


def identify(bags: Sequence[Path], out: Path, vehicle: str = 'auv8') -> dict[str, Any]:
    """``python -m bag_tools identify BAGS --vehicle V --out OUT --json`` in this process; returns its summary."""
    import contextlib
    import io
    import json

    from bag_tools.__main__ import COMMANDS
    from proc_control.cli_support import run_cli

    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = run_cli('bag_tools', 'bag_tools', COMMANDS, ['identify', *map(str, bags), '--vehicle', vehicle,
                                                            '--out', str(out), '--json'])  # fmt: skip
    if code != 0:
        raise RuntimeError(f'bag_tools identify failed ({code}): {stderr.getvalue().strip()}')
    summary: dict[str, Any] = json.loads(stdout.getvalue())
    return summary


def fly(cfg: VehicleConfig, scenario: str = 'simulation1', overlay: str = TRUTH, seed: int | None = None) -> Flight:
    """``scenario`` on the hidden plant ``overlay`` with ``cfg`` as the controller's vehicle file (no bag)."""
    s = load_scenario(scenario, scenario_overrides([overlay], [])).with_options(seed=seed)
    return Flight(cfg.source, run_scenario(cfg, s).metrics)


def truth_vehicle(vehicle: str = 'auv8', scenario: str = 'simulation1', overlay: str = TRUTH) -> VehicleConfig:
    """``vehicle`` with the hidden plant's physics: the controller's file holding the true constants."""
    cfg = load_vehicle(vehicle)
    true = load_scenario(scenario, scenario_overrides([overlay], [])).plant.plant_physics(cfg.physics)
    return dataclasses.replace(cfg, name=f'{cfg.name}-truth', source=f'{cfg.source}+{overlay}', physics=true)


def compare(
    identified: Path, vehicle: str = 'auv8', scenario: str = 'simulation1', overlay: str = TRUTH,
    seeds: Sequence[int] = (1,),
) -> dict[str, Any]:  # fmt: skip
    """The three flights per seed on the same hidden plant: the unmodified ``vehicle``, the ``identified`` overlay
    and the plant's true constants (`truth_vehicle`)."""
    files = {'vehicle_file': load_vehicle(vehicle), 'identified': load_vehicle(identified),
             'truth': truth_vehicle(vehicle, scenario, overlay)}  # fmt: skip
    runs = []
    for seed in seeds:
        runs.append({'seed': seed, **{k: fly(cfg, scenario, overlay, seed).row() for k, cfg in files.items()}})
    return {'scenario': scenario, 'plant': overlay, 'runs': runs}
