"""A thrust scale per thruster (physics/thrust_scale, issue 16): default 1 each, it multiplies the thruster's column of
T in the model (so the MPC, the open-loop allocation and a sim plant use it), and bag_tools identify writes it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from bag_tools.cmd_identify import overlay_text
from bag_tools.identify import Estimate, Identification
from proc_control.config import load_vehicle
from proc_control.model import VehicleModel, thruster_matrix
from sim.loop import plant_model
from sim.scenario import load_scenario

CFG = load_vehicle('auv8')
SCALE = [1.0, 1.0, 0.8, 1.0, 1.0, 1.1, 1.0, 1.0]


def _overlay(tmp_path: Path, physics: dict, name: str = 'scaled.yaml') -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump({'base': 'auv8', 'physics': physics}))
    return path


def test_thrust_scale_multiplies_the_thruster_columns_of_the_model(tmp_path: Path):
    assert CFG.physics.thrust_scale.tolist() == [1.0] * 8
    unscaled = thruster_matrix(CFG.physics)  # the file: 1 each
    scaled = load_vehicle(_overlay(tmp_path, {'thrust_scale': SCALE}))
    model = VehicleModel.from_physics(scaled.physics)
    assert np.allclose(model.T, unscaled * np.array(SCALE)) and np.allclose(model.T[:, 0], unscaled[:, 0])
    assert np.allclose(model.M_inv_T, model.M_inv @ model.T)
    # a plant overlay scales one thruster of the sim's plant, the controller keeps its file
    s = load_scenario('simulation1', {'plant.physics.thrust_scale.scale': SCALE})
    assert np.allclose(plant_model(CFG, s).T, unscaled * np.array(SCALE))


def test_identify_writes_the_identified_thrust_scales_times_the_files(tmp_path: Path):
    base = load_vehicle(_overlay(tmp_path, {'thrust_scale': [0.9] + [1.0] * 7}, 'base.yaml'))
    estimates = [Estimate(f'thrust_scale[T{i + 1}]', 'thrust_scale', i, 1.0, v, 0.01, True)
                 for i, v in enumerate([1.1, 0.95])]  # fmt: skip
    estimates.append(Estimate('thrust_scale[T3]', 'thrust_scale', 2, 1.0, None, None, False, 'not identifiable'))
    result = Identification(estimates, 1.0, [], [], 0)
    text = overlay_text(base, str(tmp_path / 'base.yaml'), result, ['pool.bag'])
    written = yaml.safe_load(text)['physics']['thrust_scale']
    assert np.allclose(written, [0.99, 0.95, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])  # relative to the file's T: the product
    identified = load_vehicle(_overlay(tmp_path, yaml.safe_load(text)['physics'], 'identified.yaml'))
    assert np.allclose(identified.physics.thrust_scale, written)
