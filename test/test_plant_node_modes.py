# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
plant_node's extra modes and measurement noise, through real topics.

plant_node's extra modes and measurement noise, through real topics and
the parameter services: the node publishes what the pure model
(zshaper_ros.core.plant, itself checked against an independent simulation)
computes for the same commands, modes and noise seed.
"""
import numpy as np
from plant_rig import Encoder, make_plant, move, run_lockstep, values_of
from rostest_util import ParamClient

from zshaper_ros.core.plant import extra_modes, MeasurementNoise, SpringParams, TwoMassPlant

RATE = 500.0
F64 = 'std_msgs/msg/Float64MultiArray'


def test_extra_modes_and_noise_are_the_model(ros):
    ns = '/modes'
    plant = make_plant(ros, ns, simulate_clock=True, rate_hz=RATE,
                       extra_frequency_hz=[9.0, 13.0], extra_zeta=[0.02, 0.0],
                       extra_gain=[0.3, -0.2], noise_std=1e-3, noise_seed=7)
    cmd = move(2, 250)
    try:
        got = run_lockstep(ros, plant, ns, [Encoder(F64)(u) for u in cmd])
    finally:
        ros.remove(plant)
    model = TwoMassPlant(SpringParams(), extra_modes([9.0, 13.0], [0.02, 0.0], [0.3, -0.2]))
    pos, _ = model.simulate(cmd, 1 / RATE)
    noise = MeasurementNoise(1e-3, 7)
    want = np.array([noise(p) for p in pos])
    np.testing.assert_allclose(values_of(F64, got), want, rtol=0, atol=1e-12)


def test_extra_mode_parameters_are_validated_and_change_live(ros):
    ns = '/modes_params'
    plant = make_plant(ros, ns, simulate_clock=True, rate_hz=RATE)
    params = ParamClient(ros, f'{ns}/plant')
    try:
        assert params.get(['extra_frequency_hz', 'extra_gain', 'noise_std', 'noise_seed']) == {
            'extra_frequency_hz': [], 'extra_gain': [], 'noise_std': 0.0, 'noise_seed': 0}
        bad = params.set_atomically({'extra_frequency_hz': [5.0, 7.0], 'extra_zeta': [0.1]})
        assert not bad.successful and 'extra_zeta' in bad.reason
        bad = params.set_parameters({'extra_frequency_hz': [-1.0]})[0]
        assert not bad.successful
        ok = params.set_atomically({'extra_frequency_hz': [5.0], 'extra_gain': [0.5],
                                    'noise_std': 0.01})
        assert ok.successful, ok.reason
        assert plant.plant.extra[0].frequency_hz == 5.0 and plant.plant.extra[0].gain == 0.5
        assert plant.noise.std == 0.01
    finally:
        ros.remove(plant)
