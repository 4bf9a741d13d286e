"""The figures of the augmented disturbance observer (README, docs/verification.md).

Run from the repository root: ``.venv/bin/python docs/dob_figures.py`` (about a minute). Writes

- ``docs/img/dob_comparison.png``: paper case 1 with the paper's DOB (``paper_case1``) and the
  augmented observer (``paper_case1_aug``) side by side: d against both estimates, per axis, and
  the true position error |x_r - x| of both;
- ``docs/img/dob_tradeoff.png``: true position error (max over t > 0.7 of a 1.0 run, per axis)
  against the region -2a < Re < -a of the augmented 6x6 error dynamics, for sensor noise RMS
  0, 1e-6 and 1e-5 (seed 7), a loop of SIL runs; the paper's DOB as horizontal lines.

It prints the figures it plots, as a table.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np

from tsgyro_rt.scenario import load_scenario, parse_scenario
from tsgyro_rt.sil import SilRun, run

ROOT = Path(__file__).resolve().parent.parent
IMG = ROOT / "docs" / "img"
BANDS = (100, 200, 400, 800, 1600, 3200)
NOISES = (0.0, 1e-6, 1e-5)


def position_error(r: SilRun) -> np.ndarray:
    """Max over t > 0.7 of |x_r - x| per axis."""
    m = r.t > 0.7
    return np.abs(r.Xr[m, :2] - r.X[m, :2]).max(axis=0)


def noisy(sc, noise: float):  # type: ignore[no-untyped-def]
    """A scenario with seeded sensor noise of RMS ``noise`` on both positions."""
    return dataclasses.replace(sc, noise_rms=np.array([noise, noise]), sensor_seed=7)


def band_scenario(a: float, tmp: Path):  # type: ignore[no-untyped-def]
    """paper_case1_aug with the region -2a < Re < -a for every rule (design synthesized now)."""
    text = (ROOT / "gains" / "paper_case1_aug.toml").read_text()
    text = re.sub(r"^regions = .*$", "regions = [" + ", ".join([f"[{a}, {2 * a}]"] * 4) + "]", text, flags=re.M)
    design = tmp / f"band_{a}.toml"
    design.write_text(text.replace('name = "paper_case1_aug"', f'name = "band_{a}"'))
    base = load_scenario("paper_case1_aug")
    return parse_scenario(f'name = "band_{a}"\ndesign = "{design}"\nduration = 1.0\nx0 = [0.005, 0.015, 0.0, 0.0]\n'
                          "[reference]\namplitude = [1.0, 1.2]\nfrequency = [4.17, 5.11]\n"
                          "[[disturbance]]\nkind = \"sine\"\namplitude = [1.0, 1.5]\n"
                          "frequency = [6.283185307179586, 8.63937979737193]\n", "band", base=tmp), base


def comparison() -> None:
    """dob_comparison.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = {"paper DOB (paper_case1)": run(load_scenario("paper_case1")),
            "augmented (paper_case1_aug)": run(load_scenario("paper_case1_aug"))}
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    first = next(iter(runs.values()))
    for j, name in enumerate(("d_x", "d_y")):
        ax[j].plot(first.t, first.d[:, j], "k-", lw=2.2, label=f"${name[0]}_{name[2]}$ (true)")
        for (label, r), style in zip(runs.items(), ("C3--", "C0-")):
            ax[j].plot(r.t, r.lhat[:, j], style, lw=1.2, label=f"estimate, {label}")
        ax[j].set_xlabel("t (model time)")
        ax[j].set_title(f"disturbance ${name[0]}_{name[2]}$ and its estimates")
        ax[j].legend(fontsize=8)
    for (label, r), c in zip(runs.items(), ("C3", "C0")):
        e = np.abs(r.Xr[:, :2] - r.X[:, :2])
        ax[2].semilogy(r.t, np.maximum(e[:, 0], 1e-16), c + "-", lw=1.0, label=f"|x_r - x|, {label}")
        ax[2].semilogy(r.t, np.maximum(e[:, 1], 1e-16), c + ":", lw=1.0, label=f"|y_r - y|, {label}")
    ax[2].set_xlabel("t (model time)")
    ax[2].set_title("true position error")
    ax[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(IMG / "dob_comparison.png", dpi=90)
    plt.close(fig)


def tradeoff(tmp: Path) -> None:
    """dob_tradeoff.png and the table of its figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paper = {n: position_error(run(noisy(load_scenario("paper_case1"), n))) for n in NOISES}
    aug = {}
    for a in BANDS:
        sc, _ = band_scenario(a, tmp)
        aug[a] = {n: position_error(run(noisy(sc, n))) for n in NOISES}
    print("a (region -2a < Re < -a) | noise RMS | x error | y error   (paper DOB: a = -)")
    for n in NOISES:
        print(f"  - | {n:g} | {paper[n][0]:.3g} | {paper[n][1]:.3g}")
        for a in BANDS:
            print(f"  {a} | {n:g} | {aug[a][n][0]:.3g} | {aug[a][n][1]:.3g}")
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for j, axis in enumerate("xy"):
        for n, c in zip(NOISES, ("C0", "C1", "C2")):
            ax[j].loglog(BANDS, [aug[a][n][j] for a in BANDS], c + "o-", label=f"augmented, noise RMS {n:g}")
            ax[j].axhline(paper[n][j], color=c, ls="--", lw=1, label=f"paper DOB, noise RMS {n:g}")
        ax[j].axvline(400, color="k", ls=":", lw=1)
        ax[j].set_xlabel("a: region -2a < Re < -a of the 6x6 error (dotted: committed a = 400)")
        ax[j].set_title(f"true {axis} error, max over t > 0.7")
    ax[0].set_ylabel("max |r - x|")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(IMG / "dob_tradeoff.png", dpi=90)
    plt.close(fig)


def main() -> None:
    """Write both figures."""
    import tempfile

    IMG.mkdir(parents=True, exist_ok=True)
    comparison()
    with tempfile.TemporaryDirectory() as tmp:
        tradeoff(Path(tmp))


if __name__ == "__main__":
    main()
