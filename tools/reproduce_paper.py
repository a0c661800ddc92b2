#!/usr/bin/env python3
"""Regenerate docs/results.md and its figures: the paper's Tables 3-6, Figures 6 and 8, the
Section 5.3 goal change, and what goes beyond the paper (global optimum, PX4-style constant
cruise, head wind, payload mass, parameter studies).

Every number in the report is computed here from absolute values; nothing is typed in but
the paper's own table entries. Takes about a minute on a 2-core machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from rtdpd.config import Config, replace_in
from rtdpd.paper import paper_config
from rtdpd.physics import air_density, thrust_ratio
from rtdpd.physics.atmosphere import G0
from rtdpd.planner import Planner, environment_from_config, fly_receding_horizon
from rtdpd.plots import new_figure, plot_flights, save_figure
from rtdpd.sim import GoalChange, simulate_transport

LAMS = (0.2, 0.5, 0.7)
# (Δx, Δv) -> {λ: (time s, printed time %, energy kJ, printed energy %)}: Tables 3-6.
PAPER = {
    (1.0, 0.1): {0.2: (29.73, -15.64, 28.2, 18.01), 0.5: (34.39, 0, 23.12, 0), 0.7: (40.446, 17.6, 22.39, -3.15)},
    (2.0, 0.1): {0.2: (31.19, -6.7, 29.3, 11.12), 0.5: (33.46, 0, 26.04, 0), 0.7: (38.58, 15.3, 23.16, -11.05)},
    (3.12, 0.1): {0.2: (29.0, -14.48, 27.6, 11.44), 0.5: (33.2, 0, 24.44, 0), 0.7: (38.5, 15.96, 22.89, -6.34)},
    (3.12, 0.2): {0.2: (29.0, -15.37, 27.6, 10.9), 0.5: (33.46, 0, 24.59, 0), 0.7: (38.5, 15.06, 22.83, -7.15)},
    (3.12, 0.3): {0.2: (29.93, -9.75, 28.01, 12.85), 0.5: (32.85, 0, 24.41, 0), 0.7: (38.5, 17.19, 22.83, -6.47)},
    (3.12, 0.4): {0.2: (29.93, -9.62, 28.01, 12.7), 0.5: (32.81, 0, 24.45, 0), 0.7: (38.5, 17.34, 22.83, -6.62)},
    (3.12, 0.5): {0.2: (29.96, -11.64, 28.03, 11.48), 0.5: (33.45, 0, 24.81, 0), 0.7: (38.08, 13.84, 22.76, -8.26)},
    (4.0, 0.1): {0.2: (30.89, -2.39, 28.14, 5.044), 0.5: (31.63, 0, 26.72, 0), 0.7: (36.5, 15.39, 23.63, -11.56)},
}
TABLE_OF = {1.0: "3", 2.0: "4", 3.12: "5", 4.0: "6"}


def pct(x: float, ref: float) -> str:
    return f"{100.0 * (x / ref - 1.0):+.1f} %"


def with_planner(cfg: Config, dx: float, dv: float) -> Config:
    return replace_in(cfg, "planner", interval_m=dx, dv_mps=dv)


def reproduce_tables(cfg: Config, lines: list[str]) -> dict[tuple[float, float], dict[float, object]]:
    runs: dict[tuple[float, float], dict[float, object]] = {}
    lines += [
        "## Tables 3–6: 250 m, horizon of 10 intervals",
        "",
        "Ours: the 6-DOF simulator flown by the mission logic (`rtdpd simulate`). "
        '"% vs λ = 0.5" is computed from absolute values for both; *paper printed* is the '
        "column as printed.",
        "",
    ]
    for (dx, dv), paper in PAPER.items():
        c = with_planner(cfg, dx, dv)
        runs[(dx, dv)] = {lam: simulate_transport(c, lam, 250.0) for lam in LAMS}
        r = runs[(dx, dv)]
        lines += [
            f"### Table {TABLE_OF[dx]}: Δx = {dx:g} m, Δv = {dv:g} m/s",
            "",
            "| λ | time ours (s) | time paper (s) | ours vs paper | time % vs λ=0.5 ours | paper (from values) "
            "| paper printed | energy ours (kJ) | energy paper (kJ) | ours vs paper | energy % vs λ=0.5 ours "
            "| paper (from values) | paper printed |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for lam in LAMS:
            t, e = r[lam].time_s, r[lam].energy_j / 1000  # type: ignore[attr-defined]
            pt, ptp, pe, pep = paper[lam]
            t5, e5 = r[0.5].time_s, r[0.5].energy_j / 1000  # type: ignore[attr-defined]
            lines.append(
                f"| {lam} | {t:.2f} | {pt:.2f} | {pct(t, pt)} | {pct(t, t5)} | {pct(pt, paper[0.5][0])} | {ptp:+g} % "
                f"| {e:.2f} | {pe:.2f} | {pct(e, pe)} | {pct(e, e5)} | {pct(pe, paper[0.5][2])} | {pep:+g} % |"
            )
        lines.append("")
    return runs


def figure_6(path: Path) -> None:
    cfg = paper_config()
    rho = float(air_density(cfg.environment.altitude_m))
    v = np.linspace(0.0, 12.0, 121)
    beta = np.radians(np.linspace(0.0, 40.0, 81))
    ratio = thrust_ratio(v[None, :], beta[:, None], cfg.airframe.mass_kg * G0 / 6, rho, cfg.airframe.disc_area_m2)
    fig = new_figure(figsize=(7, 4.5))
    ax = fig.subplots()
    mesh = ax.pcolormesh(v, np.degrees(beta), ratio, cmap="viridis", shading="auto")
    cs = ax.contour(v, np.degrees(beta), ratio, levels=[0.8, 0.9, 1.0, 1.1, 1.2, 1.4], colors="white", linewidths=0.8)
    ax.clabel(cs, fmt="%.1f")
    fig.colorbar(mesh, ax=ax, label="T / T_h (Eq. 29)")
    ax.set_xlabel("forward air speed v_α (m/s)")
    ax.set_ylabel("pitch β (deg)")
    ax.set_title("Figure 6: thrust ratio in forward flight (F550 rotor at hover thrust)")
    save_figure(fig, path)


def goal_change_figure(cfg: Config, path: Path) -> object:
    c = with_planner(cfg, 0.1, 0.1)
    moved = simulate_transport(c, 0.7, 2.5, goal_change=GoalChange(3.5, (5.0, 0.0)))
    fixed = simulate_transport(c, 0.7, 2.5)
    fig = new_figure(figsize=(8, 6))
    a, b = fig.subplots(2, 1, sharex=True)
    for r, label in ((fixed, "goal 2.5 m"), (moved, "goal 2.5 m, changed to 5 m at 3.5 s")):
        a.plot(r.column("t_s"), r.column("north_m"), label=label)
        b.plot(r.column("t_s"), r.column("v_north_mps"), label=label)
    for ax in (a, b):
        ax.axvline(3.5, color="grey", ls="--", lw=0.8)
        ax.grid(alpha=0.3)
    a.set_ylabel("x (m)")
    b.set_ylabel("velocity (m/s)")
    b.set_xlabel("time (s)")
    a.legend()
    fig.suptitle("Section 5.3: goal change mid-flight (Δx = 0.1 m, λ = 0.7)")
    save_figure(fig, path)
    return moved


def beyond(cfg: Config, runs: dict, lines: list[str]) -> None:  # type: ignore[type-arg]
    lines += [
        "## Beyond the paper",
        "",
        "### Receding horizon against the global optimum of the same model",
        "",
        "Reduced model (`rtdpd plan`): the RTDP of Section 2 against one finite-stage sweep over the "
        "whole journey. Gap = how much more of the Eq. 7 objective the receding horizon pays.",
        "",
        "| Δx (m) | Δv (m/s) | λ | RTDP time (s) | RTDP energy (kJ) | optimum time (s) | optimum energy (kJ) | gap |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for dx, dv in PAPER:
        c = with_planner(cfg, dx, dv)
        planner = Planner.from_config(c)
        env = environment_from_config(c)
        tab = planner.tables(env)
        for lam in LAMS:
            j = fly_receding_horizon(planner, 250.0, lam, env)
            g = planner.global_optimum(250.0, lam, env)
            jr, jg = tab.cost(j.energy_j, j.time_s, lam), tab.cost(g.energy_j, g.time_s, lam)
            lines.append(
                f"| {dx:g} | {dv:g} | {lam} | {j.time_s:.2f} | {j.energy_j / 1000:.2f} | {g.time_s:.2f} | "
                f"{g.energy_j / 1000:.2f} | {100 * (jr / jg - 1):+.2f} % |"
            )
    lines += [
        "",
        "### What a user flies today: constant cruise speed",
        "",
        "The same 6-DOF vehicle flying a PX4 mission-mode-style leg (`CruiseMission`): ramp up at the "
        "acceleration limit, cruise, brake on √(2ad), same holds and arrival test. Against the RTDP "
        "(Δx = 1 m, Δv = 0.1 m/s). 8 m/s is about the best fixed speed for this airframe; a user has to "
        "know that, the RTDP finds it from λ.",
        "",
        "| flight | time (s) | energy (kJ) | time vs RTDP λ=0.5 | energy vs RTDP λ=0.5 |",
        "|---|---|---|---|---|",
    ]
    c = with_planner(cfg, 1.0, 0.1)
    ref = runs[(1.0, 0.1)][0.5]
    for lam in LAMS:
        j = runs[(1.0, 0.1)][lam]
        lines.append(
            f"| RTDP λ = {lam} | {j.time_s:.2f} | {j.energy_j / 1000:.2f} | {pct(j.time_s, ref.time_s)} | "
            f"{pct(j.energy_j, ref.energy_j)} |"
        )
    for vc in (5.0, 8.0, 12.0):
        r = simulate_transport(c, 0.5, 250.0, cruise_mps=vc)  # λ is unused by a cruise leg
        lines.append(
            f"| cruise {vc:g} m/s | {r.time_s:.2f} | {r.energy_j / 1000:.2f} | {pct(r.time_s, ref.time_s)} | "
            f"{pct(r.energy_j, ref.energy_j)} |"
        )
    cruise = {vc: simulate_transport(c, 0.5, 250.0, cruise_mps=vc) for vc in (5.0, 12.0)}
    lines += [
        "",
        "### Per row: against constant cruise, with a 5 m/s head wind, with the 0.586 kg payload",
        "",
        "6-DOF. Cruise columns: the RTDP row against the constant-speed leg (negative = RTDP better in "
        "energy; time likewise). Head wind: 5 m/s at 10 m from B towards A (Eq. 26, neutral coast). "
        "Payload: Table 1's 0.586 kg hung on the 3.4 kg vehicle (3.986 kg), the paper's other reading "
        "of its mass.",
        "",
        "| Δx (m) | Δv (m/s) | λ | RTDP time (s) | RTDP energy (kJ) | vs 5 m/s: time, energy | "
        "vs 12 m/s: time, energy | head wind: time, energy | 3.986 kg: time, energy |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (dx, dv), row in runs.items():
        windy_cfg = replace_in(with_planner(cfg, dx, dv), "environment", wind_speed_mps=5.0, wind_from_deg=0.0)
        heavy_cfg = replace_in(with_planner(cfg, dx, dv), "payload", mass_kg=0.586)
        for lam in LAMS:
            r = row[lam]
            w = simulate_transport(windy_cfg, lam, 250.0)
            h = simulate_transport(heavy_cfg, lam, 250.0)
            c5, c12 = cruise[5.0], cruise[12.0]
            lines.append(
                f"| {dx:g} | {dv:g} | {lam} | {r.time_s:.2f} | {r.energy_j / 1000:.2f} | "
                f"{pct(r.time_s, c5.time_s)}, {pct(r.energy_j, c5.energy_j)} | "
                f"{pct(r.time_s, c12.time_s)}, {pct(r.energy_j, c12.energy_j)} | "
                f"{w.time_s:.1f} s, {w.energy_j / 1000:.1f} kJ ({pct(w.energy_j, r.energy_j)}) | "
                f"{h.time_s:.1f} s, {h.energy_j / 1000:.1f} kJ ({pct(h.energy_j, r.energy_j)}) |"
            )
    lines.append("")


def parameter_studies(cfg: Config, lines: list[str]) -> None:
    lines += [
        "## Parameters the paper does not give, and their sensitivity",
        "",
        "All at Δx = 1 m, Δv = 0.1 m/s, 250 m, 6-DOF; percentages against Table 3.",
        "",
        "### Frame drag area (C_D = 1.1; frontal / top area scaled together)",
        "",
        "| frontal, top (m²) | λ=0.2 time, energy | λ=0.5 time, energy | λ=0.7 time, energy |",
        "|---|---|---|---|",
    ]
    paper = PAPER[(1.0, 0.1)]
    base = with_planner(cfg, 1.0, 0.1)
    for front, top in ((0.05, 0.10), (0.075, 0.15), (0.10, 0.20), (0.15, 0.30)):
        fd = dataclasses.replace(base.airframe.frame_drag, frontal_area_m2=front, top_area_m2=top)
        c = dataclasses.replace(base, airframe=dataclasses.replace(base.airframe, frame_drag=fd))
        cells = []
        for lam in LAMS:
            r = simulate_transport(c, lam, 250.0)
            cells.append(
                f"{r.time_s:.1f} s ({pct(r.time_s, paper[lam][0])}), "
                f"{r.energy_j / 1000:.1f} kJ ({pct(r.energy_j / 1000, paper[lam][2])})"
            )
        mark = (
            " (default)"
            if (front, top) == (cfg.airframe.frame_drag.frontal_area_m2, cfg.airframe.frame_drag.top_area_m2)
            else ""
        )
        lines.append(f"| {front:g}, {top:g}{mark} | " + " | ".join(cells) + " |")
    tab = Planner.from_config(base).tables(environment_from_config(base))
    studies = (
        (
            "Normalisers: the exchange rate between energy and time",
            "Eₙ/Tₙ as a multiple of the hover power (the default is 1; set through explicit "
            "`energy_norm_j`/`time_norm_s`).",
            "Eₙ/Tₙ",
            [
                (
                    f"{k:g} × hover power",
                    replace_in(base, "planner", energy_norm_j=k * tab.energy_norm_j, time_norm_s=tab.time_norm_s),
                )
                for k in (0.5, 1.0, 2.0)
            ],
            lambda r: f"{r.time_s:.1f} s, {r.energy_j / 1000:.1f} kJ, {r.max_speed_mps:.1f} m/s top",
        ),
        (
            "Acceleration limit of the planner (PX4 MPC_ACC_HOR)",
            "",
            "a_max (m/s²)",
            [
                (f"{acc:g}", dataclasses.replace(base, airframe=dataclasses.replace(base.airframe, max_accel_mps2=acc)))
                for acc in (2.0, 3.0, 4.0)
            ],
            lambda r: f"{r.time_s:.1f} s, {r.energy_j / 1000:.1f} kJ",
        ),
        (
            "Set-point lead of the mission logic",
            "",
            "lead (s)",
            [(f"{lead:g}", replace_in(base, "mission", setpoint_lead_s=lead)) for lead in (0.0, 0.5, 1.0)],
            lambda r: f"{r.time_s:.1f} s, {r.energy_j / 1000:.1f} kJ, {r.final_error_m:.2f} m final error",
        ),
    )
    for heading, note, column, cases, cell in studies:
        lines += ["", f"### {heading}", ""] + ([note, ""] if note else [])
        lines += [f"| {column} | λ=0.2 | λ=0.5 | λ=0.7 |", "|---|---|---|---|"]
        for label, c in cases:
            lines.append(f"| {label} | " + " | ".join(cell(simulate_transport(c, lam, 250.0)) for lam in LAMS) + " |")
    lines += [
        "",
        "### Terminal-cost factor (reduced model, gap to the global optimum)",
        "",
        "| factor | form | λ=0.2 gap | λ=0.5 gap | λ=0.7 gap |",
        "|---|---|---|---|---|",
    ]
    for form in ("transition", "hold"):
        for factor in (0.0, 3.0, 10.0, 30.0):
            c = replace_in(base, "planner", terminal_cost_factor=factor, terminal_cost=form)
            planner = Planner.from_config(c)
            env = environment_from_config(c)
            tab = planner.tables(env)
            gaps = []
            for lam in LAMS:
                j = fly_receding_horizon(planner, 250.0, lam, env)
                g = planner.global_optimum(250.0, lam, env)
                gaps.append(
                    f"{100 * (tab.cost(j.energy_j, j.time_s, lam) / tab.cost(g.energy_j, g.time_s, lam) - 1):+.2f} %"
                )
            lines.append(f"| {factor:g} | {form} | " + " | ".join(gaps) + " |")
    lines.append("")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs", help="output folder (default docs/)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    wall = time.perf_counter()
    cfg = replace_in(paper_config(), "sim", controller="paper")  # the paper's Table 1 cascade: its Simulink vehicle
    a = cfg.airframe
    lines = [
        "# rtdpd against Mohiuddin et al. (Energies 2019)",
        "",
        "Generated by `tools/reproduce_paper.py`; do not edit by hand.",
        "",
        f"Airframe: {a.name}, {a.mass_kg} kg, payload cube {cfg.payload.frontal_area_m2} m² (C_D "
        f"{cfg.payload.drag_coefficient}) of {cfg.payload.mass_kg} kg (Section 3.7: negligible weight), frame drag "
        f"C_D {a.frame_drag.coefficient} on {a.frame_drag.frontal_area_m2} m² front / "
        f"{a.frame_drag.top_area_m2} m² top, "
        f"tilt limit {a.max_tilt_deg:g}°, acceleration limit {a.max_accel_mps2:g} m/s², rise time "
        f"{a.velocity_rise_time_s:g} s, "
        f"terminal cost {cfg.planner.terminal_cost} × {cfg.planner.terminal_cost_factor:g}, "
        f"normalisers: ratio = hover power (docs/model.md), set-point lead {cfg.mission.setpoint_lead_s:g} s, "
        f"velocity loop Table 1 PID plus drag feed-forward.",
        "",
        "Choices the paper leaves open: the frame drag area, the normalisers, the terminal multiple, "
        "the acceleration limit. The frame area comes from the study below (the value that keeps all "
        "three λ of Table 3 within its band, not a fit to one row); the others are explained in docs/model.md.",
        "",
    ]
    runs = reproduce_tables(cfg, lines)
    table3 = runs[(1.0, 0.1)]
    worst = max(
        max(
            abs(table3[lam].time_s / PAPER[(1.0, 0.1)][lam][0] - 1),
            abs(table3[lam].energy_j / 1000 / PAPER[(1.0, 0.1)][lam][2] - 1),
        )  # type: ignore[attr-defined]
        for lam in LAMS
    )
    monotone = all(
        r[0.2].time_s < r[0.5].time_s < r[0.7].time_s and r[0.2].energy_j > r[0.5].energy_j > r[0.7].energy_j  # type: ignore[attr-defined]
        for r in runs.values()
    )
    steps = [100 * (r[0.7].time_s / r[0.5].time_s - 1) for r in runs.values()]  # type: ignore[attr-defined]
    paper_steps = [100 * (p[0.7][0] / p[0.5][0] - 1) for p in PAPER.values()]
    step_lo, step_hi, paper_lo, paper_hi = min(steps), max(steps), min(paper_steps), max(paper_steps)
    summary = [
        "## Summary",
        "",
        f"- Table 3 (Δx = 1 m): every time and energy within {100 * worst:.1f} % of the paper (target ±15 %).",
        f"- In every table time rises and energy falls as λ rises: {'yes' if monotone else 'NO'}.",
        f"- Our λ = 0.5 → 0.7 step costs less time ({step_lo:+.0f} to {step_hi:+.0f} %) than the paper's "
        f"({paper_lo:+.0f} to {paper_hi:+.0f} %): with the thrust deficit the power curve rises steeply above "
        f"8 m/s, so λ = 0.5 and 0.7 settle on close cruise speeds ({table3[0.5].max_speed_mps:.1f} and "  # type: ignore[attr-defined]
        f"{table3[0.7].max_speed_mps:.1f} m/s at Δx = 1 m); the paper's normalisers, which it does not give, "  # type: ignore[attr-defined]
        "evidently valued time less.",
        "",
    ]
    lines[
        lines.index("## Tables 3–6: 250 m, horizon of 10 intervals") : lines.index(
            "## Tables 3–6: 250 m, horizon of 10 intervals"
        )
    ] = summary
    figure_6(out / "figure6_thrust_ratio.png")
    plot_flights(
        [runs[(1.0, 0.1)][lam] for lam in LAMS], out / "figure8_flights.png", title="Figure 8: Δx = 1 m, 250 m"
    )  # type: ignore[misc]
    moved = goal_change_figure(cfg, out / "goal_change.png")
    lines += [
        "Where our λ = 0.2 percentages differ from the printed ones: the paper's λ = 0.2 entries are "
        "mostly relative to the λ = 0.2 value itself (e.g. Table 3: (29.73 − 34.39) / 29.73 = −15.7 %, "
        "printed −15.64 %; relative to λ = 0.5 it is −13.6 %).",
        "",
        "## Figures",
        "",
        "![Figure 8](figure8_flights.png)",
        "",
        "![Figure 6](figure6_thrust_ratio.png)",
        "",
        "Goal change (Section 5.3): the goal moves from 2.5 m to 5 m at 3.5 s; the vehicle arrives at "
        f"{moved.column('north_m')[-1]:.2f} m after {moved.time_s:.1f} s.",  # type: ignore[attr-defined]
        "",
        "![Goal change](goal_change.png)",
        "",
    ]
    beyond(cfg, runs, lines)
    parameter_studies(cfg, lines)
    lines.append(f"_Computed in {time.perf_counter() - wall:.0f} s._")
    (out / "results.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {out / 'results.md'} and 3 figures in {time.perf_counter() - wall:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
