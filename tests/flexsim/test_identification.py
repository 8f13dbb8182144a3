"""The fit against an emulated rig drawn at random (benchmarks/bench_identify.draw_rig), short captures."""

import importlib.util
from pathlib import Path

import pytest

from flexsim.excitation import design_excitation
from flexsim.identification import simulate_capture, _nrmse

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("bench_identify", ROOT / "benchmarks" / "bench_identify.py")
bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench)


def test_fit_model_with_the_true_values_reproduces_the_rig():
    """The fit's closed-loop simulation (time-stepping friction) against the plant (exact stick-slip)."""
    import numpy as np

    from hil.rig.identify import run_in_process

    config, truth = bench.draw_rig(3)
    plan = design_excitation(bench.guess_beam(), 30.0)
    controller = run_in_process(config, plan)
    counts = np.array([r[0] for r in controller.records])
    hub, _ = simulate_capture([config.beam], np.array([bench.TORQUE_CONSTANT_SCALE]), plan, config.gauge_xi, len(counts))
    measured = (counts + 0.5) * 2 * np.pi / config.encoder_counts_per_rev
    assert _nrmse(measured, hub[0]) < 0.05


@pytest.mark.parametrize("seed", [1, 2])
def test_random_rig_frequencies_within_2_percent(seed):
    row = bench.run_seed(seed, 40.0)
    assert row["passed_validation"]
    assert all(abs(e) <= 0.02 for e in row["frequency_errors"]), row["frequency_errors"]


def test_hac_covariance_of_a_mean_under_ar1_noise_matches_the_long_run_variance():
    """The mean of an AR(1) series (coefficient rho, innovation sigma) as a one-parameter least-squares fit: its
    variance is sigma^2 / ((1 - rho)^2 n) for large n (the long-run variance), where the white-noise formula
    sigma^2 / ((1 - rho^2) n) is (1 + rho) / (1 - rho) = 19 times too small at rho = 0.9."""
    import numpy as np

    from flexsim.identification import HAC_BANDWIDTH_OF_TAU, _correlation_time, _hac_sandwich

    rng = np.random.default_rng(5)
    n, rho, sigma = 40000, 0.9, 1.0
    e = rng.normal(0.0, sigma, n)
    r = np.empty(n)
    r[0] = e[0] / np.sqrt(1 - rho**2)
    for k in range(1, n):
        r[k] = rho * r[k - 1] + e[k]
    residual = r - r.mean()
    jacobian = np.ones((n, 1))
    tau = _correlation_time(residual)
    assert tau == pytest.approx((1 + rho) / (1 - rho), rel=0.25)
    variance = _hac_sandwich(jacobian, residual, n, 1, int(np.ceil(HAC_BANDWIDTH_OF_TAU * tau)))[0, 0]
    long_run = sigma**2 / ((1 - rho) ** 2 * n)
    assert variance == pytest.approx(long_run, rel=0.25)
    white = np.var(residual) / n
    assert variance > 10 * white


def test_pseudo_true_shift_of_a_misspecified_line_is_the_projection_of_the_missing_term():
    """A straight line a + b t fitted to a rig that also has c t^2 (t uniform on [0, 1]): least squares converges on
    the projection of c t^2 on {1, t}, a - c / 6 and b + c (closed form), so the shift from the true (a, b) is
    (-c / 6, c). ``_pseudo_true_shift`` gets it from the Jacobian and the residuals against the twin at the truth."""
    import numpy as np

    from flexsim.identification import _pseudo_true_shift

    t = (np.arange(200000) + 0.5) / 200000
    a, b, c = 0.3, -1.2, 0.8
    jacobian = -np.column_stack((np.ones_like(t), t))  # residual = data - (a + b t)
    twin_residual = (a + b * t + c * t**2) - (a + b * t)
    assert np.allclose(_pseudo_true_shift(jacobian, twin_residual), [-c / 6, c], rtol=1e-6)


def test_the_twin_leaves_every_estimate_bit_for_bit_and_its_term_is_what_widens_the_intervals():
    """``identify`` with the rig's twin ensemble (``replica_of``, ``TWINS`` twins) and without: the same estimates to
    the last bit (the twins enter after the fit); the intervals differ (the model-error term: with the twins the
    ensemble's, without them the polish-shift estimate)."""
    import numpy as np

    from flexsim.identification import TWINS, identify
    from hil.rig.identify import capture_in_process, replica_of

    config, _ = bench.draw_rig(4)
    guess = bench.guess_beam()
    plan = design_excitation(guess, 30.0, torque_limit_nm=bench.TORQUE_LIMIT_NM)
    capture = capture_in_process(config, plan)
    plain = identify(capture, guess, max_evaluations=15)
    twin = identify(capture, guess, max_evaluations=15, replica=replica_of(config))
    assert [e.value for e in plain.estimates.values()] == [e.value for e in twin.estimates.values()]
    assert [f.value for f in plain.frequencies] == [f.value for f in twin.frequencies]
    assert plain.beam == twin.beam and np.array_equal(plain.predicted_strain_counts, twin.predicted_strain_counts)
    widths = {name: (plain.estimates[name].half_width, twin.estimates[name].half_width) for name in plain.estimates}
    assert sum(a != b for a, b in widths.values()) >= len(widths) - 1  # the model-error term is the twins'
    assert all(len(samples) == TWINS for samples in twin.model_error_samples.values())  # within the CPU budget
    assert plain.model_error_samples == {name: () for name in plain.noise_sigma}


def test_per_torque_constant_coordinates_round_trip_and_their_gradient_matches_differences():
    """The fit's coordinates (hub inertia and friction over the torque-constant scale, that scale as a log) map back
    to the values by name, and ``_natural_gradient`` (the delta method's matrix) equals central differences."""
    import numpy as np

    from flexsim.identification import PER_TORQUE_CONSTANT, _internal, _layout, _natural, _natural_gradient

    guess = bench.guess_beam()
    layout = _layout(guess, True)
    values = {"youngs_modulus_pa": 6.1e10, "hub_inertia_kgm2": 0.013, "tip_mass_kg": 0.07, "modal_damping_1": 0.01,
              "modal_damping_2": 0.004, "hub_friction_nms": 0.002, "coulomb_friction_nm": 0.08, "torque_constant_scale": 0.93}
    p = _internal(layout, values)
    assert p[layout.names.index("hub_inertia_kgm2")] == pytest.approx(np.log(0.013 / 0.93))
    assert p[layout.names.index("coulomb_friction_nm")] == pytest.approx(0.08 / 0.93)
    back = _natural(layout, p)
    assert all(back[name] == pytest.approx(values[name], rel=1e-12) for name in layout.names)
    # the valley of the hub plane is one coordinate: the scale's alone moves every PER_TORQUE_CONSTANT value with it
    moved = p.copy()
    moved[layout.names.index("torque_constant_scale")] += np.log(1.1)
    shifted = _natural(layout, moved)
    assert all(shifted[name] == pytest.approx(1.1 * values[name]) for name in PER_TORQUE_CONSTANT + ("torque_constant_scale",))
    gradient = _natural_gradient(layout, p)
    for j in range(len(p)):
        h = 1e-6 * max(1.0, abs(p[j]))
        up, down = p.copy(), p.copy()
        up[j] += h
        down[j] -= h
        column = [(_natural(layout, up)[n] - _natural(layout, down)[n]) / (2 * h) for n in layout.names]
        assert np.allclose(gradient[:, j], column, rtol=1e-5, atol=1e-12)


def test_transmissibility_misfit_sees_the_beam_and_not_the_hub():
    """Hub angle -> strain: what acts at the hub (its inertia, viscous friction, a gain on the torque) drops out
    (the assumed-modes truncation leaves a trace), while a 2 % EI or 5 % tip-mass change stands out by 4-6 orders."""
    import numpy as np
    from dataclasses import replace

    from flexsim.identification import _transmissibility_misfit, model_frf
    from flexsim.params import BeamParams

    beam = BeamParams()
    lines_hz = np.geomspace(0.4, 50.0, 40)
    measured = 0.7 * model_frf(beam, (0.05,), 0.008, lines_hz)
    misfit = {name: float(np.sum(_transmissibility_misfit(measured, model_frf(b, (0.05,), 0.008, lines_hz)) ** 2))
              for name, b in (("hub", replace(beam, hub_inertia_kgm2=2 * beam.hub_inertia_kgm2, hub_friction_nms=0.05)),
                              ("ei", replace(beam, youngs_modulus_pa=1.02 * beam.youngs_modulus_pa)),
                              ("tip", replace(beam, tip_mass_kg=1.05 * beam.tip_mass_kg)))}
    hub_frf_change = np.abs(np.log(model_frf(replace(beam, hub_inertia_kgm2=2 * beam.hub_inertia_kgm2), (0.05,), 0.008,
                                             lines_hz)[0] / measured[0] * 0.7))
    assert hub_frf_change.max() > 1.0  # the torque -> hub FRF itself changes by e^1 and more
    assert misfit["hub"] < 1e-4
    assert misfit["ei"] > 1e4 * misfit["hub"] and misfit["tip"] > 1e4 * misfit["hub"]


def test_start_from_the_transmissibility_finds_the_beam_under_heavy_friction():
    """Benchmark seed 13 (Coulomb 4.3 % of the limit, tip mass 0.78x the guess's): the second start's EI and tip mass
    within 2 % (the torque -> hub FRF start, the first, has EI -4 %, tip mass -36 %, hub inertia +93 %), its damping
    the guess's."""
    import math

    from flexsim.excitation import design_excitation
    from flexsim.identification import _internal, _layout, _natural, _transmissibility_start
    from hil.rig.identify import capture_in_process

    config, truth = bench.draw_rig(13)
    guess = bench.guess_beam()
    plan = design_excitation(guess, 60.0, torque_limit_nm=bench.TORQUE_LIMIT_NM)
    capture = capture_in_process(config, plan)
    layout = _layout(guess, True)
    start = {"youngs_modulus_pa": guess.youngs_modulus_pa, "hub_inertia_kgm2": guess.hub_inertia_kgm2,
             "tip_mass_kg": guess.tip_mass_kg, "hub_friction_nms": 0.0, "coulomb_friction_nm": guess.coulomb_friction_nm,
             "torque_constant_scale": 1.0, "modal_damping_1": 0.005, "modal_damping_2": 0.005}
    values = _natural(layout, _transmissibility_start(capture, guess, layout, _internal(layout, start)))
    assert values["youngs_modulus_pa"] == pytest.approx(truth["youngs_modulus_pa"], rel=0.02)
    assert values["tip_mass_kg"] == pytest.approx(truth["tip_mass_kg"], rel=0.02)
    assert math.isclose(values["modal_damping_2"], 0.005)


def _reference_closed_loop(beams, torque_scales, plan, gauge_xi, samples, substeps):
    """The fit model's closed loop written with numpy array operations, all beams at once (the form
    ``simulate_capture`` had before its time loop was compiled): the commander's law through
    ``excitation.commanded_torque_nm``, the friction sub-steps of the module docstring."""
    import numpy as np

    from flexsim.excitation import commanded_torque_nm
    from flexsim.identification import _discrete

    mats = [_discrete(b, gauge_xi, plan.period_s / substeps) for b in beams]
    phi, gamma_f = np.array([m[0] for m in mats]), np.array([m[2] for m in mats])
    gamma_u = np.array([m[1] for m in mats]) * torque_scales[:, None]
    hub_c, rate_c, strain_c = (np.array([m[i] for m in mats]) for i in (3, 4, 5))
    authority = np.einsum("pi,pi->p", rate_c, gamma_f)
    coulomb = np.array([b.coulomb_friction_nm for b in beams])
    static = np.array([b.static_friction_nm for b in beams])
    stribeck = np.array([b.stribeck_velocity_rad_s for b in beams])
    x = np.zeros((len(beams), phi.shape[1]))
    previous, start_rate = np.zeros(len(beams)), np.zeros(len(beams))
    hub, states = np.empty((len(beams), samples)), np.empty((len(beams), samples, phi.shape[1]))
    feedforward = plan.feedforward_nm()
    for k in range(samples):
        angle = np.einsum("pi,pi->p", hub_c, x)
        hub[:, k], states[:, k] = angle, x
        rate = (angle - previous) / plan.period_s if k else np.zeros_like(angle)
        previous = angle
        torque = commanded_torque_nm(plan, feedforward[k], angle, rate)
        for _ in range(substeps):
            free = np.einsum("pij,pj->pi", phi, x) + gamma_u * torque[:, None]
            end_rate = np.einsum("pi,pi->p", rate_c, free)
            cap = coulomb + (static - coulomb) * np.exp(-(start_rate / stribeck) ** 2)
            friction = np.clip(-end_rate / authority, -cap, cap)
            x = free + gamma_f * friction[:, None]
            start_rate = end_rate + authority * friction
    return hub, np.einsum("pgi,pki->pkg", strain_c, states)


def test_compiled_closed_loop_equals_the_array_form():
    """``simulate_capture`` (its time loop compiled) against the same closed loop in numpy array operations, for three
    beams at once (heavy friction, none, a light tip) at 4 and 16 friction decisions per period: equal to rounding."""
    import numpy as np
    from dataclasses import replace

    from flexsim.identification import simulate_capture

    config, _ = bench.draw_rig(13)
    plan = design_excitation(bench.guess_beam(), 30.0, torque_limit_nm=bench.TORQUE_LIMIT_NM)
    beams = [config.beam, replace(config.beam, coulomb_friction_nm=0.0, static_friction_nm=0.0),
             replace(config.beam, tip_mass_kg=0.01, youngs_modulus_pa=0.8 * config.beam.youngs_modulus_pa)]
    scales = np.array([0.95, 1.0, 1.1])
    samples = plan.samples * 2 // 3  # the friction moves and part of the multisine
    for substeps in (4, 16):
        hub, strain = simulate_capture(beams, scales, plan, config.gauge_xi, samples, substeps)
        ref_hub, ref_strain = _reference_closed_loop(beams, scales, plan, config.gauge_xi, samples, substeps)
        assert np.ptp(ref_hub[0]) > 0.1 and np.ptp(ref_strain[0]) > 1e-5  # the loop moved
        assert np.allclose(hub, ref_hub, rtol=0.0, atol=1e-9 * np.abs(ref_hub).max())
        assert np.allclose(strain, ref_strain, rtol=0.0, atol=1e-9 * np.abs(ref_strain).max())


@pytest.mark.slow
def test_a_local_fit_that_switches_a_mode_off_ends_there_and_the_second_start_finds_the_rig(monkeypatch):
    """Benchmark seed 13 (Coulomb 4.3 % of the limit): the search from the torque-FRF start drives zeta2 to its bound;
    that local fit is stopped at the step that puts it there (status -2, the callback), and the search from the
    transmissibility start meets every accuracy goal of issue 22 against the rig's true values."""
    import flexsim.identification as ident

    layout = ident._layout(bench.guess_beam(), True)
    damping = [i for i, name in enumerate(layout.names) if name.startswith("modal_damping_")]
    ends = []
    real = ident.least_squares

    def recording(fun, x0, **kwargs):
        solution = real(fun, x0, **kwargs)
        if kwargs.get("callback") is not None:
            ends.append((solution.status, solution.x[damping]))
        return solution

    monkeypatch.setattr(ident, "least_squares", recording)
    row = bench.run_seed(13, 60.0)
    stopped = [zetas for status, zetas in ends if status == -2]
    assert len(stopped) == 1 and max(stopped[0]) >= ident.DAMPING_AT_BOUND * layout.upper[damping[0]]
    assert row["passed_validation"]
    assert all(row["goals"][goal] for goal in ("f1_f2", "hub_inertia", "tip_mass", "coulomb")), row["goals"]


def _misspecified_line(rng, truth, noise_std, bias_std, t, cell_width):
    """Data of a rig ``truth[0] + truth[1] t + b(truth) t^2 + noise``: the straight line's model misses the term
    ``b t^2``, with ``b(theta)`` a rough function of the truth,
    N(0, bias_std^2) drawn afresh in every cell of width ``cell_width`` of theta[0] (the model error changes with the
    values, as the stick-slip events do)."""
    import numpy as np

    def bias(theta):
        cell = int(np.floor(theta[0] / cell_width)) % 2**32
        return bias_std * np.random.default_rng(cell).standard_normal()

    def data(theta, noise=True):
        clean = theta[0] + theta[1] * t + bias(theta) * t**2
        return clean + (rng.normal(0.0, noise_std, len(t)) if noise else 0.0)

    return data(truth), lambda theta: data(theta, noise=False), bias


def test_twin_ensemble_errors_of_a_misspecified_line_are_the_projection_of_each_twins_missing_term():
    """On a linear model the Gauss-Newton step is the fit itself, so each twin's estimate minus truth is the
    projection of the twin's missing term on the model: ``b(theta_k) t^2`` on {1, t}, t uniform on [0, 1], is
    ``b(theta_k) (-1/6, 1)`` (closed form). The first twin's truth is the fit; the others' are drawn with the
    covariance plus the first twin's shift (their sample covariance over 3000 twins)."""
    import numpy as np

    from flexsim.identification import _twin_ensemble_errors

    rng = np.random.default_rng(3)
    t = (np.arange(4000) + 0.5) / 4000
    design = np.column_stack((np.ones_like(t), t))
    measured, twin_data, bias = _misspecified_line(rng, np.array([0.4, -0.7]), 0.05, 0.2, t, 1e-3)
    x = np.linalg.lstsq(design, measured, rcond=None)[0]
    covariance = np.array([[4e-4, -1e-4], [-1e-4, 9e-4]])
    truths = []

    def twin_residual(truth):
        truths.append(truth.copy())
        return twin_data(truth) - design @ x

    bounds = (np.full(2, -np.inf), np.full(2, np.inf))
    errors = _twin_ensemble_errors(-design, x, covariance, twin_residual, lambda v: v, bounds, 3000, lambda: 0.0)
    expected = np.array([np.array([-1 / 6, 1.0]) * bias(truth) for truth in truths])
    assert np.allclose(errors, expected, rtol=1e-6, atol=1e-9)
    assert np.array_equal(truths[0], x)
    shift = errors[0]  # the first twin's estimate minus x
    drawn = np.cov(np.array(truths[1:]).T)
    assert np.allclose(drawn, covariance + np.outer(shift, shift), rtol=0.08, atol=1e-5)


def test_ensemble_intervals_of_a_misspecified_line_cover_95_percent_and_noise_alone_does_not():
    """Coverage over 400 rigs of the line with the rough missing term (its slope error twice the noise's): the
    ensemble interval (noise sigma from the white-noise covariance, 6 twins, Student quantile) covers each
    coefficient in 95 % +- 3 % of the draws; the noise interval alone in far fewer (the model error is a bias it
    cannot see), and with the normal quantile instead of the Student one fewer than 95 %."""
    import numpy as np
    from scipy.stats import norm

    from flexsim.identification import _ensemble_half_widths, _twin_ensemble_errors

    rng = np.random.default_rng(11)
    t = (np.arange(2000) + 0.5) / 2000
    design = np.column_stack((np.ones_like(t), t))
    noise_std = 0.05
    covariance = noise_std**2 * np.linalg.inv(design.T @ design)
    noise_sigma = np.sqrt(np.diag(covariance))
    bias_std = 2.0 * float(noise_sigma[1])  # the missing term moves the slope by b: twice the noise's sigma
    bounds = (np.full(2, -np.inf), np.full(2, np.inf))
    covered = {"ensemble": 0, "noise": 0, "normal": 0}
    draws = 400
    for _ in range(draws):
        truth = rng.normal([0.4, -0.7], 0.1)
        measured, twin_data, _ = _misspecified_line(rng, truth, noise_std, bias_std, t, 1e-4)
        x = np.linalg.lstsq(design, measured, rcond=None)[0]
        errors = _twin_ensemble_errors(-design, x, covariance, lambda th, twin=twin_data, fit=x: twin(th) - design @ fit,
                                       lambda v: v, bounds, 6, lambda: 0.0)
        miss = np.abs(x - truth)
        covered["ensemble"] += np.sum(miss <= _ensemble_half_widths(noise_sigma, errors))
        covered["noise"] += np.sum(miss <= norm.ppf(0.975) * noise_sigma)
        covered["normal"] += np.sum(miss <= norm.ppf(0.975) * np.sqrt(noise_sigma**2 + np.mean(errors**2, axis=0)))
    share = {k: v / (2 * draws) for k, v in covered.items()}
    assert 0.92 <= share["ensemble"] <= 0.98, share
    assert share["noise"] < 0.85 and share["normal"] < share["ensemble"], share


def test_ensemble_half_widths_reduce_to_the_normal_and_the_student_interval():
    """No model error: ``1.96 sigma``; no noise: the Student interval of K samples, ``t(0.975, K) rms(e)``."""
    import numpy as np
    from scipy.stats import t as student_t

    from flexsim.identification import Z95, _ensemble_half_widths

    errors = np.array([[0.0, 1.0], [0.0, -2.0], [0.0, 0.5], [0.0, 1.5]])
    widths = _ensemble_half_widths(np.array([0.3, 0.0]), errors)
    assert widths[0] == pytest.approx(Z95 * 0.3, rel=1e-6)
    assert widths[1] == pytest.approx(student_t.ppf(0.975, 4) * np.sqrt(np.mean(errors[:, 1] ** 2)), rel=1e-12)


def test_twin_ensemble_stops_before_a_twin_would_pass_the_cpu_budget():
    """Each twin costs 10 s of the (fake) CPU clock: with 35 s left the third twin ends at 30 s and a fourth would end
    at 40 s, so three run; a twin the envelope stopped (None) is left out of the errors but its cost counts."""
    import numpy as np

    from flexsim.identification import _twin_ensemble_errors

    clock = {"s": 0.0}
    calls = []

    def twin_residual(truth):
        clock["s"] += 10.0
        calls.append(truth)
        return None if len(calls) == 2 else np.array([1.0, 0.0, -1.0])

    jacobian = -np.ones((3, 1))
    bounds = (np.full(1, -np.inf), np.full(1, np.inf))
    errors = _twin_ensemble_errors(jacobian, np.zeros(1), np.eye(1), twin_residual, lambda v: v, bounds, 6,
                                   lambda: clock["s"], 35.0)
    assert len(calls) == 3 and errors.shape == (2, 1)
