"""
Truth plant, sensors and the simulated rig.

Nominal == linear model, physics of the truth terms, determinism, and speed-independent sanity of
the sensor models.
"""
import math

import numpy as np
import pytest

from scp_ros.config.loader import load_config
from scp_ros.control.model import DiscreteModel, power_from_duty
from scp_ros.hardware.bridge import FrameError, SampleProcessor
from scp_ros.hardware.velocity import VelocityEstimator
from scp_ros.sim.daq import encoder_counts, quantise_duty
from scp_ros.sim.plant import TruthPlant
from scp_ros.sim.rig import SimulatedRig


def duty_sequence(n, seed=1):
    rng = np.random.default_rng(seed)
    d = np.repeat(rng.uniform(0.0, 0.28, size=(n // 50 + 1, 2)), 50, axis=0)[:n]
    return d


def test_nominal_plant_tracks_linear_model_over_a_long_run(write_params):
    cfg = load_config(write_params({'plant.nominal': True}))
    plant = TruthPlant(cfg.plant, cfg.sample_time)
    dm = DiscreteModel.from_params(cfg.model, cfg.sample_time)
    x = np.zeros(4)
    worst = 0.0
    for duty in duty_sequence(5000):  # 200 s
        plant.step(duty)
        x = dm.step(x, power_from_duty(cfg.model, duty))
        worst = max(worst, float(np.max(np.abs(plant.x - x))))
    assert worst < 1e-6
    assert plant.t == pytest.approx(200.0, abs=1e-12)


def test_truth_steady_state_includes_gravity_stiffening_and_mismatch(config_path):
    cfg = load_config(config_path)
    p = cfg.plant
    plant = TruthPlant(p, cfg.sample_time)
    duty = np.array([0.05, 0.12])
    for _ in range(int(300 / cfg.sample_time)):
        plant.step(duty)
    P = plant.powers(duty)
    b1, b2 = p.bundles
    # thermal steady state with convection lambda (1 + beta dT): P = lam dT (1 + beta dT)
    for Pi, bi, dTi in zip(P, (b1, b2), plant.x[2:]):
        assert bi.lam * dTi * (1 + p.convection_beta * dTi) == pytest.approx(Pi, rel=1e-6)
    dT1, dT2 = plant.x[2:]
    theta = plant.x[0]
    torque = (
        p.r * (b2.c * dT2 - b1.c * dT1)
        - p.r**2 * (b1.k0 + b2.k0 + p.kappa * (dT1 + dT2)) * theta
        + p.gravity_torque * math.cos(theta)
    )
    assert abs(torque) < 1e-7
    assert plant.joint_stiffness() == pytest.approx(p.r**2 * (2 * 319.0 + 3.0 * (dT1 + dT2)))


def test_stiff_integrator_is_converged(config_path):
    cfg = load_config(config_path)
    coarse = TruthPlant(cfg.plant, cfg.sample_time, substeps=8)
    fine = TruthPlant(cfg.plant, cfg.sample_time, substeps=64)
    for duty in duty_sequence(1500):
        coarse.step(duty)
        fine.step(duty)
        assert abs(coarse.x[0] - fine.x[0]) < math.radians(0.005)


def test_same_seed_same_run_other_seed_other_noise(config_path):
    def run(seed):
        rig = SimulatedRig(load_config(config_path).with_values(plant__seed=seed))
        frames = []
        for duty in duty_sequence(500):
            frames.append(rig.frame())
            rig.apply(duty)
        return np.array(frames)
    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a[:, 2:], c[:, 2:])


def test_sensor_models():
    assert quantise_duty([0.5, 1.3], 10).tolist() == [round(0.5 * 1023) / 1023, 1.0]
    assert quantise_duty([-0.2], 0).tolist() == [0.0]
    assert encoder_counts(math.radians(0.2), 2048) == 1.0
    assert encoder_counts(math.radians(0.05), 2048) == 0.0


def test_ir_sensor_lag_noise_and_resolution(config_path):
    cfg = load_config(config_path)
    rig = SimulatedRig(cfg)
    readings, truth = [], []
    for _ in range(1500):
        f = rig.frame()
        readings.append(f[2])
        truth.append(rig.plant.temperatures[0])
        rig.apply([0.15, 0.0])
    readings, truth = np.array(readings), np.array(truth)
    steady = slice(1000, None)
    assert np.std(readings[steady] - truth[steady]) == pytest.approx(0.15, rel=0.15)
    assert np.allclose(np.round(readings / 0.02) * 0.02, readings)


def test_bridge_core_calibrates_and_rejects_bad_frames(config_path):
    cfg = load_config(config_path)
    proc = SampleProcessor.from_values(cfg.values)
    s = proc.process([0.0, 57.0, 30.0, 31.0])
    assert s.theta == pytest.approx(57 * 2 * math.pi / 2048)
    assert (s.T1, s.T2) == (30.0, 31.0)
    with pytest.raises(FrameError, match='3 values'):
        proc.process([0.0, 1.0, 2.0])
    with pytest.raises(FrameError, match='non-finite'):
        proc.process([0.04, float('nan'), 30.0, 31.0])


def test_velocity_estimate_is_smoother_than_differencing():
    Ts, res = 0.04, 2 * math.pi / 2048
    est = VelocityEstimator(Ts, res)
    t = np.arange(0, 20, Ts)
    theta = 0.1 * np.sin(2 * math.pi * 0.1 * t)
    true_w = 0.1 * 2 * math.pi * 0.1 * np.cos(2 * math.pi * 0.1 * t)
    meas = np.round(theta / res) * res
    w = np.array([est.update(ti, th) for ti, th in zip(t, meas)])
    raw = np.diff(meas) / Ts
    err_est = np.sqrt(np.mean((w[100:] - true_w[100:]) ** 2))
    err_raw = np.sqrt(np.mean((raw[99:] - true_w[100:]) ** 2))
    assert err_est < 0.3 * err_raw


def riccati_iteration_gain(Ts, resolution, accel_sigma, iterations):
    """Kalman gain of the constant-velocity filter by iterating its Riccati recursion."""
    F = np.array([[1.0, Ts], [0.0, 1.0]])
    G = np.array([[0.5 * Ts**2], [Ts]])
    Q = G @ G.T * accel_sigma**2
    Rm = resolution**2 / 12.0
    P = np.eye(2)
    for _ in range(iterations):
        Pp = F @ P @ F.T + Q
        K = Pp[:, 0] / (Pp[0, 0] + Rm)
        P = Pp - np.outer(K, Pp[0, :])
    return K


@pytest.mark.parametrize('Ts, counts, accel_sigma', [
    (0.04, 2048, 0.2), (0.01, 2048, 0.2), (0.04, 4096, 2.0), (0.1, 512, 0.05)])
@pytest.mark.slow
def test_velocity_gain_from_the_riccati_equation_matches_the_iterated_recursion(
        Ts, counts, accel_sigma):
    res = 2 * math.pi / counts
    est = VelocityEstimator(Ts, res, accel_sigma)
    assert est.gain == pytest.approx(riccati_iteration_gain(Ts, res, accel_sigma, 20000),
                                     rel=1e-9)
    # the iteration had converged: fewer steps give the same gain
    assert riccati_iteration_gain(Ts, res, accel_sigma, 10000) == pytest.approx(
        riccati_iteration_gain(Ts, res, accel_sigma, 20000), rel=1e-12)
