"""The MITM scenario: the UAV flies its own, untouched loop; a receiver behind the attacked link
compares KF, SE and KF+SE on one draw of the two extra measured states."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .._validation import InputError
from ..analysis import sensor_loss_conditioning
from ..decoders.secure import DEFAULT_METHOD
from ..filters.batch import run_checked
from ..metrics import attack_estimate_rmse, position_error, rmse
from ..models import quadrotor
from ..scenarios import Scenario
from ..simulate import simulate_receiver
from ..systems import LTISystem
from .config import (
    POSITIONS,
    PRIOR_STD,
    attack_tol,
    check_window_fits,
    decoder_method,
    make_attack,
    method_options,
    n_steps,
    noise_cov,
    q_and_horizon,
    secure_design,
)
from .estimators import (
    array_tag,
    decode_stream,
    finite_or_none,
    kfse_rows,
    make_estimators,
    se_rows,
    secure_estimates,
    with_fallback,
)
from .result import ScenarioRun, silent


def extra_states(s: Scenario) -> tuple[str, ...]:
    """The states a MITM scenario measures beyond ``[model].measure``, drawn by its seed."""
    quad = quadrotor()
    design_rng = np.random.default_rng(s.seed).spawn(3)[0]
    others = [n for n in quad.state_names if n not in s.model.measure]
    if s.model.random_extra > len(others):
        raise InputError(
            f"[model].random_extra must be at most {len(others)}; got {s.model.random_extra}"
        )
    extra = design_rng.choice(others, size=s.model.random_extra, replace=False)
    return tuple(sorted((str(e) for e in extra), key=quad.state_names.index))


def run_mitm(
    s: Scenario,
    progress: Callable[[str], None] = silent,
    *,
    extra: tuple[str, ...] | None = None,
    lqr_loop: bool = True,
) -> ScenarioRun:
    """MITM on the telemetry link: the UAV's own loop is untouched; compare KF, SE, KF+SE.

    ``extra`` replaces the seed's draw of the extra measured states (same attack and noise
    streams: they come from the seed); ``lqr_loop=False`` skips decoding the LQR loop beside
    the flown one (a figure's comparison, not a metric).
    """
    quad = quadrotor()
    rng = np.random.default_rng(s.seed)
    _, attack_rng, noise_rng = rng.spawn(3)
    if extra is None:
        extra = extra_states(s)
    others = [n for n in quad.state_names if n not in s.model.measure]
    bad = [e for e in extra if e not in others]
    if bad:
        raise InputError(f"extra names {bad}, not among the unmeasured states {others}")
    sensors = tuple(s.model.measure) + tuple(sorted(extra, key=quad.state_names.index))
    n, p, dt = quad.n_states, len(sensors), quad.dt
    N = n_steps(s, dt)
    C = quad.measure(*sensors)

    progress(f"MITM: designing the secure gain for {', '.join(sensors)}")
    design = secure_design(quad, sensors, s)
    # the closed loops the design built and analysed (A0 + BG, its LQR reference's too): the
    # flown loop's analysis is the design's own, retargeted to the scenario's q
    loops = {"secure": (design.A_closed, design.report),
             "lqr": (design.lqr.A_closed, design.lqr_report)}
    fly = s.controller.design
    systems = {
        name: LTISystem(A_cl, C, dt=dt, sensor_names=sensors, state_names=quad.state_names)
        for name, (A_cl, _) in loops.items()
    }
    system = systems[fly]
    q, T, report = q_and_horizon(s, system, f"the {fly} design", loops[fly][1])
    check_window_fits(s, N, T, dt, f"the {fly} design")
    method, tol = decoder_method(s), attack_tol(s)

    x0 = np.zeros(n)
    x0[[quad.state_names.index(k) for k in POSITIONS]] = s.reference.start
    attack = make_attack(s, sensors, N, dt, attack_rng)
    filters = make_estimators(s, system, T, own_decoders=False, x0=np.zeros(n),
                          P0=np.full(n, PRIOR_STD**2))
    progress(f"MITM: simulating {N} steps (T={T}, q={q}) with {', '.join(filters)}")
    traj = simulate_receiver(
        system, x0, N,
        process_cov=noise_cov(s.noise.process_std, n),
        meas_cov=noise_cov(s.noise.measurement_std, p),
        attack=attack, rng=noise_rng,
    )
    # the record is checked once, where it is made (simulate_receiver); every estimator and
    # decoder below takes its rows through an unchecked internal entry
    Ys = traj.measurements
    estimates = {k: run_checked(filters[k], Ys) for k in ("KF", "KF (gated)")}
    # each window decoded once per method; the SE row and the KF+SE rows share the results
    se_name = se_rows(s)
    decoded, se = {}, {}
    for m, name in se_name.items():
        progress(f"MITM: decoding every window with {m!r}")
        decoded[m] = decode_stream(system, T, m, tol, Ys, method_options(s, m))
        se[name] = secure_estimates(system, T, decoded[m], tol, traj.attack)
    if method != DEFAULT_METHOD:
        # the default KF+SE: where its decoder (l0) cannot answer a window, l1's answer of the
        # same window stands in (its time added: l1 runs only then)
        decoded["KF+SE"] = with_fallback(decoded[method], decoded[DEFAULT_METHOD])
    for name, m, _ in kfse_rows(s):
        estimates[name] = run_checked(filters[name], Ys,
                                      decoded=decoded.get(name, decoded[m]).results)
    e_se = se["SE"][1]

    # The decoder on the LQR loop, for the paper's heatmap comparison: the UAV flies the LQR loop
    # through the same attack; the window length is the secure design's (LQR gives none).
    other = "lqr" if fly == "secure" else "secure"
    if lqr_loop:
        progress(f"MITM: SE on the {other} loop for comparison")
        traj_other = simulate_receiver(
            systems[other], x0, N,
            process_cov=noise_cov(s.noise.process_std, n),
            meas_cov=noise_cov(s.noise.measurement_std, p),
            attack=attack, rng=np.random.default_rng(s.seed + 1),
        )
        _, e_other, exact_other, *_ = secure_estimates(
            systems[other], T,
            decode_stream(systems[other], T, DEFAULT_METHOD, tol, traj_other.measurements),
            tol, traj_other.attack,
        )

    pos = [quad.state_names.index(k) for k in POSITIONS]
    valid = np.arange(N) >= T - 1  # every method scored where the SE has an estimate
    true_pos = traj.states[:, pos]
    x_est = {"KF": estimates["KF"].x, "KF (gated)": estimates["KF (gated)"].x}
    # what the KFs leave unexplained is their attack estimate
    e_est = {name: Ys - x_est[name] @ C.T for name in x_est}
    method_of = {"KF": None, "KF (gated)": None}
    for m, name in se_name.items():
        x_est[name], e_est[name], method_of[name] = se[name][0], se[name][1], m
    for name, m, _ in kfse_rows(s):
        x_est[name], e_est[name] = estimates[name].x, estimates[name].attack_estimate
        method_of[name] = m  # the same windows as the SE with that method
    # every row is scored on the same steps: from T − 1 on, where each estimator that answered
    # at all has an estimate (a decoder that cannot answer the first windows moves every row's
    # first scored step, not only its own)
    has = {name: valid & np.isfinite(xs).all(axis=1) for name, xs in x_est.items()}
    common = np.logical_and.reduce([valid, *(h for h in has.values() if h.any())])
    metrics = {}
    for name, xs in x_est.items():
        d = position_error(xs[:, pos], true_pos)
        m = method_of[name]
        scored = common & has[name]
        row = {
            # None: the method answered no window (no estimate to score)
            "position_rmse": finite_or_none(rmse(xs[scored][:, pos] - true_pos[scored])),
            "final_position_error": finite_or_none(float(d[-1])),
            "attack_estimate_rmse": attack_estimate_rmse(e_est[name][valid], traj.attack[valid]),
            "exact_window_fraction": None,
            "decode_ms_median": None,
            # windows whose flagged set at the newest step is the true attacked set
            "support_fraction": None,
            # windows the method could not answer (skipped: the last answer carried on)
            "unanswered_windows": None,
        }
        if m is not None:
            _, _, exact, support, answered = se[se_name[m]]
            row.update(
                exact_window_fraction=float(exact.mean()),
                decode_ms_median=float(np.median(decoded.get(name, decoded[m]).seconds) * 1e3),
                support_fraction=float(support.mean()),
                unanswered_windows=int((~answered).sum()),
            )
        metrics[name] = row
    # the design computed the loops' figure at its horizon and q: read, not recomputed
    design_loss = {"secure": design.sensor_loss, "lqr": design.lqr_sensor_loss}

    def sensor_loss(name, k):
        r = design_loss[name]
        return r if (r.horizon, r.q) == (T, k) else sensor_loss_conditioning(systems[name], T, k)

    info = {
        "sensors": list(sensors),
        "q": q,
        "horizon": T,
        "steps": N,
        "scored_steps": int(common.sum()),  # the steps every row's position_rmse is over
        "method": method,
        "attack_tol": tol,
        "flown_design": fly,
        "report": report,
        "designs": design.to_dict(),  # the secure design and its LQR reference
        # how well x0 is determined when the attacker holds the same sensors all window long
        "sensor_loss_sigma_min": {
            name: {
                str(k): {"sigma_min": r.sigma_min, "worst_sensors": list(r.worst_sensors)}
                for k in dict.fromkeys((1, q))  # once when q = 1
                for r in [sensor_loss(name, k)]
            }
            for name in systems
        },
    }
    arrays = {
        "time": np.arange(N) * dt,
        "states": traj.states,
        "measurements": traj.measurements,
        "attack": traj.attack,
        "attack_mask": traj.attack_mask,
        **{f"x_{array_tag(name)}": xs for name, xs in x_est.items()},
        f"attack_estimate_{fly}": e_se,
        "supports_secure": np.asarray(design.report.supports),
        "supports_lqr": np.asarray(design.lqr_report.supports),  # the LQR loop's analysis
    }
    if lqr_loop:
        info[f"exact_window_fraction_{other}_loop"] = float(exact_other.mean())
        arrays[f"attack_estimate_{other}"] = e_other
        arrays[f"attack_{other}"] = traj_other.attack
    return ScenarioRun(s, metrics, arrays, info)
