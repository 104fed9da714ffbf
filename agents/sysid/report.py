"""Figures and the Markdown report of a sysid run (the paper's Figs. 3, 4, 6, 7 and Table 2)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cdra_gym.paper import TABLE2 as PAPER_TABLE2  # noqa: E402


def figures(out: Path, data: Any, best: str, best_model: Any, split: Any, dynamic: dict, replays: dict) -> list[str]:
    """Write the PNGs into ``out`` and return their file names."""
    out.mkdir(parents=True, exist_ok=True)
    names = []
    dt = data.metadata["dt"]
    rec0 = data.record == 0
    t = np.arange(int(rec0.sum())) * dt

    fig, ax = plt.subplots(figsize=(8, 3.2))
    for i, n in enumerate("CBA"):
        ax.plot(t, data.u[rec0, i], lw=1, label=f"pulley {n}")
    ax.set(xlabel="time (s)", ylabel="pulley angle (rad)", title="Input signals (record 0)")
    ax.legend(loc="upper right", fontsize=8)
    names.append(_save(fig, out / "inputs.png"))

    fig, ax = plt.subplots(figsize=(8, 3.2))
    ax.plot(t, data.y[rec0, 0], lw=1, label="x")
    ax.plot(t, data.y[rec0, 1], lw=1, label="y")
    ax.set(xlabel="time (s)", ylabel="end effector (m)", title="Output positions (record 0)")
    ax.legend(loc="upper right", fontsize=8)
    names.append(_save(fig, out / "outputs.png"))

    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(data.y[:, 0], data.y[:, 1], ",", alpha=0.5, label="chirp data")
    for name, rep in replays.items():
        ax.plot(rep["reference"][:, 0], rep["reference"][:, 1], lw=1.5, label=name)
    ax.set(xlabel="x (m)", ylabel="y (m)", title="Workspace covered", aspect="equal")
    ax.legend(fontsize=8)
    names.append(_save(fig, out / "workspace.png"))

    pred = best_model.predict(data.u_ident)
    err = pred - data.y_ident
    fig, ax = plt.subplots(figsize=(7, 3.5))
    bins = np.linspace(np.percentile(err, 0.5), np.percentile(err, 99.5), 41)
    for part, idx in split.parts().items():
        ax.hist(err[idx].ravel(), bins=bins, histtype="step", label=part)
    ax.set(xlabel="error = output - target (m)", ylabel="count", title=f"Error histogram, {best}")
    ax.legend(fontsize=8)
    names.append(_save(fig, out / "error_histogram.png"))

    fig, axes = plt.subplots(2, 2, figsize=(7, 7))
    parts = {**split.parts(), "all": np.arange(len(pred))}
    for ax, (part, idx) in zip(axes.ravel(), parts.items(), strict=True):
        tt, oo = data.y_ident[idx].ravel(), pred[idx].ravel()
        r = np.corrcoef(tt, oo)[0, 1]
        ax.plot(tt, oo, ".", ms=1, alpha=0.4)
        lim = [min(tt.min(), oo.min()), max(tt.max(), oo.max())]
        ax.plot(lim, lim, "k--", lw=0.8)
        ax.set(title=f"{part}: R = {r:.8f}", xlabel="target (m)", ylabel="output (m)")
    fig.suptitle(f"Regression, {best}")
    names.append(_save(fig, out / "regression.png"))

    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    tr = np.arange(len(dynamic["trace_plant"])) * dt
    for i, c in enumerate("xy"):
        axes[i].plot(tr, dynamic["trace_plant"][:, i], "k", lw=1.2, label="plant")
        axes[i].plot(tr, dynamic["trace_static"][:, i], lw=1, label="static")
        axes[i].plot(tr, dynamic["trace_dynamic"][:, i], "--", lw=1, label="dynamic, free run")
        axes[i].set_ylabel(f"{c} (m)")
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("time (s)")
    axes[0].set_title("Held-out record: plant and surrogates")
    names.append(_save(fig, out / "free_run.png"))

    if replays:
        fig, axes = plt.subplots(1, len(replays), figsize=(5 * len(replays), 4.5), squeeze=False)
        for ax, (name, rep) in zip(axes[0], replays.items(), strict=True):
            ax.plot(rep["reference"][:, 0], rep["reference"][:, 1], "k:", lw=1, label="reference")
            ax.plot(rep["plant"][:, 0], rep["plant"][:, 1], "k", lw=1.2, label="plant")
            ax.plot(rep["static"][:, 0], rep["static"][:, 1], lw=1, label="static")
            ax.plot(rep["dynamic"][:, 0], rep["dynamic"][:, 1], "--", lw=1, label="dynamic")
            ax.set(title=f"{name}, open loop", xlabel="x (m)", ylabel="y (m)", aspect="equal")
            ax.legend(fontsize=8)
        names.append(_save(fig, out / "replay.png"))

    if "deadband" in dynamic:
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        tr = np.arange(1, len(dynamic["deadband_plant"]) + 1) * dt
        for i, c in enumerate("xy"):
            axes[i].plot(tr, dynamic["deadband_plant"][:, i], "k", lw=1.2, label="plant")
            axes[i].plot(tr, dynamic["deadband_static"][:, i], lw=1, label="static")
            axes[i].plot(tr, dynamic["deadband"][:, i], "--", lw=1, label="deadband model, free run")
            if "chain" in dynamic:
                axes[i].plot(tr, dynamic["chain"][:, i], ":", lw=1.5, label="chain model, free run")
            axes[i].set_ylabel(f"{c} (m)")
        axes[0].legend(fontsize=8)
        axes[1].set_xlabel("time (s)")
        axes[0].set_title("Held-out record from rest: plant, static map and the state-space models")
        names.append(_save(fig, out / "free_run_deadband.png"))
    return names


def predictability_figure(out: Path, pred: dict, dt: float) -> str:
    """predictability.png from a run's ``metrics["predictability"]``: left, the plant's own replays
    with input noise, their mean departure from the records over time; right, the dynamic model's
    free run from the measured state against the static map, by horizon."""
    out.mkdir(parents=True, exist_ok=True)
    has_curve = bool(pred.get("horizon_curve"))
    fig, axes = plt.subplots(1, 2 if has_curve else 1, figsize=(11 if has_curve else 6, 4), squeeze=False)
    ax = axes[0, 0]
    static_rms = float(np.sqrt(pred["static_on_test_records"]["mse"]))
    for level in pred["levels"]:
        if level["eps"] > 0:
            d = np.asarray(level["mean_departure_m"])
            ax.semilogy(
                np.arange(1, len(d) + 1) * pred["curve_every"] * dt,
                np.maximum(d, 1e-9),
                lw=1,
                label=f"input noise {level['eps']:g} rad",
            )
    ax.axhline(static_rms, color="k", ls="--", lw=1, label="static map's RMS error (held-out records)")
    ax.set(
        xlabel="time from rest (s)", ylabel="mean |replay - record| (m)", title="The plant replayed with noisy inputs"
    )
    ax.legend(fontsize=8)
    if has_curve:
        ax = axes[0, 1]
        hz = np.array([c["horizon"] for c in pred["horizon_curve"]]) * dt
        model = [c["model"]["mse"] for c in pred["horizon_curve"]]
        static = np.array([c["static"]["mse"] for c in pred["horizon_curve"]])
        ax.loglog(hz, model, "o-", label="deadband model, free run from the measured state")
        if pred.get("horizon_curve_chain"):
            hc = np.array([c["horizon"] for c in pred["horizon_curve_chain"]]) * dt
            ax.loglog(hc, [c["model"]["mse"] for c in pred["horizon_curve_chain"]], "^-", label="chain model, same")
        ax.loglog(hz, static, "s-", label="static map, same samples")
        ax.loglog(hz, static / 5, "k:", lw=1, label="static / 5")
        ax.set(xlabel="horizon (s)", ylabel="MSE (m^2)", title="Free run by horizon (held-out records)")
        ax.legend(fontsize=8)
    return _save(fig, out / "predictability.png")


def _save(fig: plt.Figure, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path.name


def _idx(offset: int) -> str:
    return "k" if offset == 0 else f"k{offset:+d}"


def _fmt(x: float) -> str:
    return f"{x:.3e}"


def _command(metrics: dict) -> str:
    """The command of the run that stored ``metrics`` (older runs: rebuilt from their arguments)."""
    if "command" in metrics:
        return metrics["command"]
    args = metrics["run"]["args"]
    opts = [f"--{k.replace('_', '-')} {args[k]}" for k in ("out", "models_dir", "docs") if args.get(k)]
    return " ".join(["python -m agents.sysid", *opts, "--no-progress" if args.get("no_progress") else ""]).strip()


def markdown(metrics: dict, fig_dir: str) -> str:
    """The report: Table 2 beside the paper's, LM vs Adam, the dynamic model, the replays, targets."""
    run = metrics["run"]
    command = _command(metrics)
    lines = [
        "# System identification: chirp data and neural surrogates",
        "",
        f"Generated by `{command}` on {run['date']} (git {run['git_revision'] or 'unknown'}), "
        f"seed {run['seed']}, a single run. Wall time {run['seconds']:.1f} s on {run['cpus']} CPU core(s), "
        f"{run['torch_threads']} torch thread(s); timings are from this single run. "
        "Do not edit by hand: rerun the command.",
        "",
        "## Data",
        "",
    ]
    d = metrics["data"]
    exc = d["excitation"]
    lines += [
        f"{exc['n_records']} records of {exc['record_duration']} s, each from rest in the home pose, "
        f"{d['n_samples']} samples at {d['dt'] * 1e3:.0f} ms: `u` = pulley angles after each control step "
        "(commanded, rate limited), `y` = end-effector position at the same instant. "
        f"Excitation mode `{exc['mode']}`: a linear chirp per joint (amplitude {exc['amplitude_min']:.2f}-"
        f"{exc['amplitude_max']:.2f} x joint_limit, softly kept {exc['joint_margin']} rad inside the stops, "
        f"links within +-{exc['link_angle_max']} rad), band from {exc['f_start_min']}-{exc['f_start_max']} Hz "
        f"rising or falling to {exc['f_end_min']}-{exc['f_end_max']} Hz, random phase, {exc['ramp']} s fade-in; "
        "the pulleys get the angles that hold that pose with the backlash taken up against gravity "
        "(`holding_pulley_angles`: link angle + backlash/2), so each pulley signal is the sum of the chirps "
        "of the joints inboard of its link (the cable coupling).",
        "",
        f"- pulley angles covered: min {np.round(d['u_min'], 2).tolist()}, max {np.round(d['u_max'], 2).tolist()} rad; "
        f"end effector x in [{d['y_min'][0]:.2f}, {d['y_max'][0]:.2f}] m, y in [{d['y_min'][1]:.2f}, {d['y_max'][1]:.2f}] m.",
    ]
    for name, rep in metrics.get("replay", {}).items():
        lines.append(
            f"- {name}: holding pulley angles min {np.round(rep['u_range'][0], 2).tolist()}, "
            f"max {np.round(rep['u_range'][1], 2).tolist()} rad."
        )
    lines += [
        f"- samples with a slack cable (|tension| < 1e-6 N): {d['slack_fraction']:.2%}; a joint within 1 mrad of its stop: {d['stop_fraction']:.2%}.",
        f"- static map from physics alone, y = FK(u - backlash/2): MSE {_fmt(d['physics_static_mse'])} m^2 over all records, "
        "per record "
        + ", ".join(_fmt(x) for x in d["physics_static_mse_per_record"])
        + " m^2: where the arm's weight keeps every cable loaded the end effector is a static function of the "
        f"pulley angles (median record {_fmt(float(np.median(d['physics_static_mse_per_record'])))} m^2); what is "
        "left comes from the moments when a link leaves its cable.",
        "",
        "Why these settings (measured by the same CLI on small extra datasets, `diagnostics` in metrics.json):",
        "",
    ]
    for name, diag in metrics.get("diagnostics", {}).items():
        lines.append(
            f"- `{name}` ({diag['what']}): slack cables {diag['slack_fraction']:.1%} of samples, joints at a stop "
            f"{diag['stop_fraction']:.1%}, FK(u - backlash/2) MSE {_fmt(diag['physics_static_mse'])} m^2."
        )
    lines += [
        "",
        "Independent chirps on the pulleys (the paper's literal setting) drive the joints into their stops and "
        "the stops push links across their deadband; faster bands let the pulleys outrun gravity, so the links "
        "leave their cables and swing inside the pi/3 backlash. Either way the end effector stops being a "
        "function of the pulley angles, and no static net can meet Table 2. The joint-space chirps keep the "
        "arm where the tasks and the MPC use it"
        + (
            ": the rhombus and circle need holding pulley angles up to "
            f"{max(max(r['u_range'][1]) for r in metrics['replay'].values()):.2f} rad, and the data cover up to "
            f"{max(d['u_max']):.2f} rad; the MPC's |u| <= pi/3 box is covered from {max(d['u_min']):.2f} rad up "
            f"(the links are kept within +-{exc['link_angle_max']} rad, beyond the tasks' workspace)."
            if metrics.get("replay")
            else "."
        )
        + (
            f" Note for the MPC: holding the rhombus takes pulley angles up to {max(metrics['replay']['rhombus']['u_range'][1]):.2f} rad "
            "(its left vertex (1.2, 0) needs every joint at its limit), more than Table 3's pi/3 = 1.05 rad."
            if "rhombus" in metrics.get("replay", {})
            else ""
        ),
        "",
        "![inputs](" + f"{fig_dir}/inputs.png) ![outputs]({fig_dir}/outputs.png)",
        "",
        f"![workspace]({fig_dir}/workspace.png)",
        "",
        "## Static surrogates (Table 2)",
        "",
        "3 -> H tanh -> 2 with mapminmax scaling, Levenberg-Marquardt (`torch-levenberg-marquardt`'s step with a "
        "closed-form Jacobian, trainlm's damping schedule), random division of the samples of the identification "
        "records, validation-based early stopping (6 fails). MSE in m^2 over samples and both coordinates, std of "
        "the squared errors, R over both outputs flattened (as nftool), R^2 (the paper's CI_s).",
        "",
        "| model | part | ours: MSE +- std | R | R^2 | paper: MSE +- std | R | CI_s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in PAPER_TABLE2:
        if name not in metrics:
            continue
        for part in ("train", "validation", "test"):
            m = metrics[name][part]
            p = PAPER_TABLE2[name][part]
            lines.append(
                f"| {name} | {part} | {_fmt(m['mse'])} +- {_fmt(m['mse_std'])} | {m['r']:.8f} | {m['r2']:.8f} | "
                f"{p[0]:.5e} +- {p[1]:.4g} | {p[2]:.6f} | {p[3]:.6f} |"
            )
    lines += ["", "Training (epochs, stop reason, seconds) and the held-out records (never used to fit):", ""]
    lines += ["| model | epochs | stop | s | held-out records MSE | R |", "|---|---|---|---|---|---|"]
    for name in PAPER_TABLE2:
        if name in metrics:
            tr, ho = metrics[name]["training"], metrics[name]["heldout_records"]
            lines.append(
                f"| {name} | {tr['epochs']} | {tr['stop_reason']} | {tr['seconds']:.1f} | {_fmt(ho['mse'])} | {ho['r']:.8f} |"
            )
    lab = metrics["lm_vs_adam"]
    lines += [
        "",
        f"Best 20-neuron model (by validation MSE): `{metrics['best_static']}`, shipped as `agents/surrogates/models/static.pt`.",
        "",
        f"![error histogram]({fig_dir}/error_histogram.png)",
        "",
        f"![regression]({fig_dir}/regression.png)",
        "",
        "## Levenberg-Marquardt against Adam",
        "",
        f"Same net (3-{lab['hidden']}-2), split {lab['split']}, initial weights and stopping rule; Adam full batch, "
        f"learning rate {lab['adam']['lr']}, up to {lab['adam']['max_epochs']} epochs or {lab['adam']['time_limit']} s.",
        "",
        "| method | epochs | s | test MSE | R |",
        "|---|---|---|---|---|",
    ]
    for meth in ("lm", "adam"):
        m = lab[meth]
        lines.append(
            f"| {meth} | {m['epochs']} | {m['seconds']:.1f} | {_fmt(m['test']['mse'])} | {m['test']['r']:.8f} |"
        )
    reach = lab["adam_seconds_to_lm_val"]
    lines += [
        "",
        f"{lab['verdict']} Adam reached LM's final validation MSE "
        + (f"after {reach:.1f} s." if reach is not None else "at no point within its budget."),
        "",
        "## Dynamic surrogate",
        "",
    ]
    dyn_name = "dynamic-narx-residual"
    dm = metrics[dyn_name]
    arch = dm["architecture"]
    lines += [
        f"`{dyn_name}`: y[k+1] = s(u[k+1]) + g(r[{_idx(1 - arch['na'])}..k], u[k+1], du[{_idx(3 - arch['nb'])}..k+1]) with "
        f"s the best static net (frozen), r = y - s(u) its residual and g a {arch['residual_n_in']}-"
        f"{arch['residual_hidden']}-2 tanh net. Fitted one step ahead, such a NARX drifts or diverges once fed its "
        "own outputs, so g is trained in free run (Adam through time on random windows of "
        f"{dm['training']['window']} steps, the MPC's prediction horizon), keeping the weights with the best free-run "
        "MSE on the validation record. The `test` figures below are free runs over whole held-out records from rest "
        "(the model never sees a measured output after its initial history).",
        "",
        "| part | free-run MSE +- std | R | R^2 | one-step MSE | static on the same samples |",
        "|---|---|---|---|---|---|",
    ]
    for part in ("train", "validation", "test"):
        m = dm[part]
        lines.append(
            f"| {part} | {_fmt(m['mse'])} +- {_fmt(m['mse_std'])} | {m['r']:.8f} | {m['r2']:.8f} | "
            f"{_fmt(dm[part + '_one_step']['mse'])} | {_fmt(dm[part + '_static']['mse'])} |"
        )
    gain = dm["test_static"]["mse"] / max(dm["test"]["mse"], 1e-300)
    lines += [
        "",
        f"Training: {dm['training']['iterations']} iterations, best validation free run at iteration "
        f"{dm['training']['best_iteration']} (0 = the initial weights, g = the mean residual, i.e. the static model), "
        f"{dm['training']['seconds']:.1f} s. On the held-out records the static model's MSE is {gain:.2f}x the dynamic "
        "model's. The static net's random-split test MSE is its approximation error on the data where the cables stay "
        "loaded; the held-out records' larger error comes from the moments when a link leaves its cable (see the "
        "per-record physics-only errors above), which neither the static map nor this NARX predicts when run free.",
        "",
        f"![free run]({fig_dir}/free_run.png)",
        "",
    ]
    lines += predictability_section(metrics, fig_dir, "##")
    if metrics.get("replay"):
        lines += [
            "## Open-loop replay of the paper's references",
            "",
            "The plant is driven with the pulley angles that hold each reference point (inverse kinematics "
            "warm-started along the path, then `holding_pulley_angles`), which the plant rate-limits; the "
            "applied pulley angles go through both surrogates (the dynamic one in free run from rest). "
            "RMSE and largest gap in mm:",
            "",
            "| reference | plant vs reference | static vs plant | dynamic vs plant | static vs reference | dynamic vs reference | rate-limited steps |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, rep in metrics["replay"].items():
            g = rep["gaps"]
            cells = [
                f"{g[k]['rmse'] * 1e3:.2f} / {g[k]['max_abs'] * 1e3:.1f}"
                for k in (
                    "plant_vs_reference",
                    "static_vs_plant",
                    "dynamic_vs_plant",
                    "static_vs_reference",
                    "dynamic_vs_reference",
                )
            ]
            lines.append(f"| {name} | " + " | ".join(cells) + f" | {rep['rate_limited_steps']} |")
        lines += [
            "",
            "Rate-limited steps counts the commanded steps larger than pi/16. Along the rhombus the IK has to switch "
            "between the two mirror-image folded poses at the left vertex (1.2, 0), where every joint is at its "
            "limit: the pulleys jump there at the rate limit, the links leave their cables, and the plant's own path "
            "departs from the reference, which is what its large gap shows; the surrogates, fed the same pulley "
            "angles, stay close to the reference instead.",
            "",
            f"![replay]({fig_dir}/replay.png)",
            "",
        ]
    tm = metrics.get("timing")
    if tm:
        lines += [
            "## Evaluation cost",
            "",
            f"Measured in this run (best of 5 x {tm['calls']} calls): static `predict` {tm['static_predict_us']:.0f} us, "
            f"`jacobian` {tm['static_jacobian_us']:.0f} us; dynamic `step` {tm['dynamic_step_us']:.0f} us, "
            f"`jacobians` {tm['dynamic_jacobians_us']:.0f} us.",
            "",
        ]
    lines += _targets(metrics, "##")
    return "\n".join(lines)


def _vec(xs: list[float], fmt: str = "{:.1%}") -> str:
    return "/".join(fmt.format(x) for x in xs)


def _hold_text(hold: str, exc: dict, backlash_deg: float) -> str:
    """How the pulleys held the links in a run's data (``ChirpConfig.hold``, resolved)."""
    if hold == "feedback":
        return (
            "the pulleys follow the inverse deadband from the measured link angles and speeds (`ChirpConfig.hold` "
            "= `feedback`, `agents.classical.InverseDeadband`, the law of `ik-bc`): each pulley keeps the edge of "
            f"its {backlash_deg:.0f} degree deadband that drives its link against it and changes edges when the "
            "link runs ahead of its target, the way the tasks are tracked"
        )
    if hold == "acceleration":
        return (
            f"the pulleys hold each link on the edge of its {backlash_deg:.0f} degree deadband that accelerates it "
            f"the way its target accelerates (`ChirpConfig.hold` = `acceleration`), crossing the deadband along a "
            f"{exc['flip_time']} s S-curve at every extreme of the link's target speed"
        )
    return (
        f"the pulleys hold each link on the edge of its {backlash_deg:.0f} degree deadband that its load takes up "
        "(`ChirpConfig.hold` = `load`)"
    )


def world_section(metrics: dict, fig_dir: str) -> str:
    """The section of a world other than the paper's, every figure from ``metrics`` (a stored
    metrics.json of ``python -m agents.sysid --params ...``)."""
    from cdra_gym.physics import ArmParams

    world, params = metrics["world"], metrics["arm_params"]
    paper = ArmParams().to_dict()
    changed = {k: v for k, v in params.items() if v != paper[k]}
    run, d, exc = metrics["run"], metrics["data"], metrics["data"]["excitation"]
    backlash_deg = np.degrees(params["backlash"])
    lines = [
        f"## The `{world}` world: {', '.join(f'{k} = {v}' for k, v in changed.items()) or 'the paper defaults'}",
        "",
        f"Generated by `{_command(metrics)}` on {run['date']} (git {run['git_revision'] or 'unknown'}), seed "
        f"{run['seed']}, a single run of {run['seconds']:.1f} s; stored in `{fig_dir}/metrics.json`, from which "
        "this section is rendered (`python -m agents.sysid --render-only --docs docs`).",
        "",
        "### Data",
        "",
        f"{exc['n_records']} records of {exc['record_duration']} s from rest, {d['n_samples']} samples. The joint "
        f"chirps are those of the paper's world; {_hold_text(d['hold'], exc, backlash_deg)}. Fraction of "
        "samples with each cable C/B/A engaged "
        f"on the edge below the pulley (link = pulley - backlash/2): {_vec(d['edge_fraction']['minus'])}; "
        f"above it: {_vec(d['edge_fraction']['plus'])}; no cable engaged (slack) on {d['slack_fraction']:.1%} "
        f"of samples; a joint at its stop on {d['stop_fraction']:.1%}. The static map from physics alone, "
        f"FK(u - backlash/2), misses the end effector by MSE {_fmt(d['physics_static_mse'])} m^2.",
        "",
        "### Static nets",
        "",
        "| model | random-split test MSE | R | held-out records MSE | R |",
        "|---|---|---|---|---|",
    ]
    for name in PAPER_TABLE2:
        if name in metrics:
            m, ho = metrics[name]["test"], metrics[name]["heldout_records"]
            lines.append(f"| {name} | {_fmt(m['mse'])} | {m['r']:.5f} | {_fmt(ho['mse'])} | {ho['r']:.5f} |")
    lines += [
        "",
        "### Dynamic surrogates against the static map, free run over the held-out records",
        "",
        "Each dynamic model runs free over whole held-out records from rest (it sees no measured output after "
        "its initial state); `static on the same samples` is the best static net "
        f"(`{metrics['best_static']}`) on exactly those samples.",
        "",
        "| model | free-run test MSE | R | static on the same samples: MSE | R | static / dynamic |",
        "|---|---|---|---|---|---|",
    ]
    for name in (k for k in metrics if k.startswith("dynamic-")):
        m, st = metrics[name]["test"], metrics[name]["static_on_test_records"]
        lines.append(
            f"| `{name}` | {_fmt(m['mse'])} | {m['r']:.5f} | {_fmt(st['mse'])} | {st['r']:.5f} | "
            f"{st['mse'] / max(m['mse'], 1e-300):.2f}x |"
        )
    db = metrics.get("dynamic-deadband")
    if db:
        tr, arch = db["training"], db["architecture"]
        lines += [
            "",
            f"`dynamic-deadband` (`agents.surrogates.DeadbandSurrogate`) carries the absolute link angles and "
            f"their speeds as its state: each step a 9-{arch['hidden']}-3 tanh net changes the speeds of the "
            "links (what moves a link no cable holds: joint friction, the reaction of the other links), the "
            f"links coast, and the play operator clips each link to within +-backlash/2 = "
            f"+-{backlash_deg / 2:.0f} degrees of its pulley (the cables are stiff and overdamped: an engaged "
            "link moves with its pulley), then the joint stops clip the relative angles; y = FK of the link "
            f"angles. Trained by Adam through time on windows of {tr['window']} steps ({tr['iterations']} "
            f"iterations, best validation free run at {tr['best_iteration']}, {tr['seconds']:.1f} s); with the "
            f"net at zero (play operator and coasting only) its free-run test MSE is "
            f"{_fmt(db['test_physics_only']['mse'])} m^2."
            + (
                " No iteration improved the validation free run on the start, so the shipped net is its "
                "start (output weights at 0.01 of a random draw): in effect the play operator and coasting "
                "alone, which is what the NN-MPC plans on in this world."
                if tr["best_iteration"] == 0
                else ""
            ),
            "",
            "What it learns that the static map cannot: at one pulley angle a link can sit anywhere within its "
            f"{backlash_deg:.0f} degree deadband, so the end effector is no function of the pulley angles and the "
            "static net can only return an average over the data; the deadband model remembers where each link "
            "is, moves it only when an edge of its deadband reaches it, and lets it coast in between.",
        ]
    ch = metrics.get("dynamic-chain")
    if ch:
        ident, arch = ch["identification"], ch["architecture"]
        fitted, built = ident["fitted"], ident["by_construction"]
        lines += [
            "",
            "`dynamic-chain` (`agents.surrogates.ChainSurrogate`) has the same state and deadbands, but moves the "
            "links by the equations of motion of a planar chain of three bars on a fixed base: the mass matrix "
            "couples the links, so a cable that pushes one link moves the others as the arm does, and each cable "
            "edge and joint stop is an inelastic one-sided contact met by impulses through the chain's inverse "
            f"mass matrix ({arch['iterations']} sweeps of sequential impulses). Its three ratios were identified "
            f"by least squares on the {ident['free_samples']} identification samples where every link is free "
            "(the chain's equations are linear in them); the plant has by construction:",
            "",
            "| ratio | identified | the plant by construction |",
            "|---|---|---|",
            f"| inertia, I / (m L^2) | {fitted['inertia']:.4f} | {built['inertia']:.4f} |",
            f"| payload, m_p / m | {fitted['payload']:.4f} | {built['payload']:.4f} |",
            f"| joint damping, c / (m L^2) (1/s) | {fitted['damping']:.4f} | {built['damping']:.4f} |",
            "",
            "What it learns that the static map cannot: where each link is inside its deadband and how the "
            "chain carries it there, from the identified inertia and friction. What it adds to the deadband "
            "model: the reaction of the other links when one is pushed or caught, which the deadband model's "
            "independent clips leave out; over a whole record that decides where each link is when its next "
            "edge arrives.",
        ]
    hz = db.get("test_horizon") if db else None
    if hz:
        span = f" ({hz['horizon'] * metrics['data']['dt'] * 1e3:.0f} ms)"
        lines += [
            "",
            f"Predictions from the measured state, as the NN-MPC makes them: from every {hz['stride']}th sample of "
            f"the held-out records ({hz['windows']} windows), `dynamic-deadband` runs {hz['horizon']} steps"
            f"{span} ahead from the measured link angles and speeds; the static net maps the same inputs.",
            "",
            "| model | MSE | R |",
            "|---|---|---|",
            f"| `dynamic-deadband`, {hz['horizon']} steps from the measured state | {_fmt(hz['model']['mse'])} | "
            f"{hz['model']['r']:.5f} |",
            *(
                [
                    f"| `dynamic-chain`, the same windows | {_fmt(ch['test_horizon']['model']['mse'])} | "
                    f"{ch['test_horizon']['model']['r']:.5f} |"
                ]
                if ch and "test_horizon" in ch
                else []
            ),
            f"| static net on the same samples | {_fmt(hz['static']['mse'])} | {hz['static']['r']:.5f} |",
            "",
            f"Static / deadband model: {hz['static']['mse'] / max(hz['model']['mse'], 1e-300):.1f}x.",
        ]
    lines += ["", f"![free run, deadband model]({fig_dir}/free_run_deadband.png)", ""]
    lines += predictability_section(metrics, fig_dir, "###")
    tm = metrics.get("timing", {})
    if "deadband_step_us" in tm:
        lines += [
            f"Evaluation cost (numpy, best of 5 in this run): `step` {tm['deadband_step_us']:.0f} us, "
            f"`jacobians` {tm['deadband_jacobians_us']:.0f} us, a {tm['horizon']}-step free run with its "
            f"sensitivities (`linearise`) {tm['deadband_horizon_linearise_us'] / 1e3:.2f} ms"
            + (f"; the chain model's `step` {tm['chain_step_us']:.0f} us." if "chain_step_us" in tm else "."),
            "",
        ]
    lines += _targets(metrics, "###")
    return "\n".join(lines)


def _targets(metrics: dict, heading: str) -> list[str]:
    """The run's targets as a table under a heading of level ``heading``."""
    lines = [f"{heading} Targets", "", "| target | measured | met |", "|---|---|---|"]
    for t in metrics["targets"]:
        lines.append(f"| {t['target']} | {t['measured']} | {'yes' if t['met'] else '**no**'} |")
    return [*lines, ""]


def _seconds(v: float, unit: str = " s") -> str:
    return "never" if not np.isfinite(v) else f"{v:.2f}{unit}"


def predictability_section(metrics: dict, fig_dir: str, heading: str) -> list[str]:
    """Markdown lines on how far ahead the plant itself can be predicted (``metrics["predictability"]``,
    written by ``agents.sysid.predictability``); none if the run skipped it."""
    pred = metrics.get("predictability")
    if not pred:
        return []
    st = pred["static_on_test_records"]
    lines = [
        f"{heading} How far ahead the plant can be predicted",
        "",
        "A free run predicts a whole record from its initial state and its inputs alone: where the plant "
        "itself, replayed with inputs off by a small error, leaves the record, a model whose own errors act as "
        "much does too, however right its structure. Each "
        "record's recorded pulley angles were replayed on a fresh plant from the same rest state with "
        "Gaussian noise added to every input (`agents.sysid.predictability`):",
        "",
        "| input noise (rad) | held-out records, replay MSE (m^2) | R | median time to depart by 1 mm / 1 cm / 10 cm (s), all records |",
        "|---|---|---|---|",
    ]
    for level in pred["levels"]:
        t = level["median_time_to_departure_s"]
        te = level.get("test")
        times = " / ".join(_seconds(v, unit="") for v in t.values())
        mse = f"{_fmt(te['mse'])} | {te['r']:.5f}" if te else "- | -"
        lines.append(f"| {level['eps']:g} | {mse} | {times} |")
    lines += [
        f"| static map (`{metrics['best_static']}`), same samples | {_fmt(st['mse'])} | {st['r']:.5f} | |",
        "",
    ]
    noisy = [lv for lv in pred["levels"] if lv["eps"] > 0 and lv.get("test")]
    finest = min(noisy, key=lambda lv: lv["eps"]) if noisy else None
    if finest is not None:
        ratio = st["mse"] / max(finest["test"]["mse"], 1e-300)
        lines += [
            f"With inputs off by {finest['eps']:g} rad the plant's own replay of the held-out records has MSE "
            f"{_fmt(finest['test']['mse'])} m^2; static / replay = {ratio:.3g}, where the free-run target asks "
            "any model for static / model >= 5. "
            + (
                "The plant's trajectory is not determined by its inputs to the precision a fitted model can "
                "reach: no model, the plant's own equations included, can meet that target on these records, "
                "and a free run over whole records measures the plant's sensitivity, not the model."
                if ratio < 5
                else "Over these records the plant is determined by its inputs finely enough for a free run "
                "to measure the model."
            ),
            "",
        ]
    fb = pred.get("feedback_hold")
    if fb:
        lines += [
            f"The same replays of {fb['n_records']} records taken with the `feedback` hold instead (the pulleys "
            "following the inverse deadband from the measured link angles, the way the tasks are tracked: the "
            "links then coast along their edges): "
            + ", ".join(
                f"input noise {lv['eps']:g} rad, replay MSE {_fmt(lv['test']['mse'])} m^2, median time to depart by "
                f"10 cm {_seconds(lv['median_time_to_departure_s']['0.1'])}"
                for lv in fb["levels"]
            )
            + ". No model can free-run such records, which is why the excitation of a world without gravity is "
            "the `acceleration` hold (`ChirpConfig.hold`).",
            "",
        ]
    curve = pred.get("horizon_curve")
    if curve:
        dt = metrics["data"]["dt"]
        chain = {c["horizon"]: c for c in pred.get("horizon_curve_chain", [])}
        lines += [
            "The state-space models' free run from the measured state over growing horizons (every "
            f"{curve[0]['stride']}th sample of the held-out records), beside the static map on the same samples:",
            "",
            "| horizon | windows | deadband model MSE | chain model MSE | static MSE | static / deadband | static / chain |",
            "|---|---|---|---|---|---|---|",
        ]
        for c in curve:
            cc = chain.get(c["horizon"])
            st_mse = c["static"]["mse"]
            lines.append(
                f"| {c['horizon']} steps ({c['horizon'] * dt:.2f} s) | {c['windows']} | {_fmt(c['model']['mse'])} | "
                + (_fmt(cc["model"]["mse"]) if cc else "-")
                + f" | {_fmt(st_mse)} | {st_mse / max(c['model']['mse'], 1e-300):.1f}x | "
                + (f"{st_mse / max(cc['model']['mse'], 1e-300):.1f}x" if cc else "-")
                + " |"
            )
        lines.append("")
    lines += [f"![predictability]({fig_dir}/predictability.png)", ""]
    return lines


def page_text(docs: Path) -> str:
    """DOCS/sysid.md from the stored metrics alone: the paper's world, then every other world stored
    under DOCS/sysid/*/metrics.json (by name)."""
    main_json = docs / "sysid" / "metrics.json"
    worlds = sorted((docs / "sysid").glob("*/metrics.json"))
    if not main_json.is_file() and not worlds:
        raise FileNotFoundError(f"no metrics stored under {docs / 'sysid'}: run python -m agents.sysid --docs {docs}")
    if main_json.is_file():
        text = markdown(json.loads(main_json.read_text()), "sysid")
    else:
        text = "# System identification: chirp data and neural surrogates\n"
    for js in worlds:
        text += "\n" + world_section(json.loads(js.read_text()), f"sysid/{js.parent.name}")
    return text
