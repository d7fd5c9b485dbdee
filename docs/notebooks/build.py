"""Write the notebooks of docs/notebooks from the cells below (python docs/notebooks/build.py).

They are committed unexecuted; tests/test_notebooks.py executes each top to bottom."""
from pathlib import Path

import nbformat as nbf

HERE = Path(__file__).resolve().parent

TINY = ('["scene.D=8.0", "scene.L=8.0", "scene.ends=\'periodic\'", "initial.N=120", '
        '"run.measure_every=0.02", "run.snapshot_every=0.05", "run.settle_stages=2"]')

NOTEBOOKS = {
    "quickstart": [
        ("md", "# jaxgran quick start\n\nBuild a drum scene from a configuration, settle an initial state, "
               "run it with a callback, read the run file back and plot. The scene here is tiny so that the "
               "notebook runs in a minute on a laptop CPU; `config.load()` with no overrides gives the "
               "default scene of `jaxgran run`, and `experiments/*.toml` the paper's runs."),
        ("code", "import jaxgran\nfrom jaxgran import config, io, plots\n\n"
                 f"cfg = config.load(None, {TINY} + ['run.revolutions=0.2'])\n"
                 "scene = config.scene_from(cfg)\nprint(scene.effects, scene.collision_time() / scene.dt, 'steps per contact')"),
        ("code", "series = []\nrun = jaxgran.Run.create(cfg, 'runs/quickstart', force=True)\n"
                 "run.execute(progress=False, callback=lambda r, m: series.append((r.revolutions, float(m['S_r']))))\n"
                 "series[-3:]"),
        ("code", "data = io.read_run('runs/quickstart')\nprint(sorted(data['series']), data['spacetime']['axial'].shape)\n"
                 "files = plots.make_all('runs/quickstart')\n[f.name for f in files]"),
        ("code", "from IPython.display import Image\nImage(filename='runs/quickstart/drum.png', width=700)"),
        ("md", "Lower level: the same run by hand, with the engine's pieces."),
        ("code", "from jaxgran import initial, measures\nsim = jaxgran.Simulation(scene, chunk=100)\n"
                 "init = initial.drum_initial(scene, 120, seed=1)\nstate = initial.settle(sim, init, stages=2)\n"
                 "state = sim.run(state, 500)\nm = measures.make_measure(scene)(state)\n"
                 "print(float(m['S_a']), float(m['S_r']), float(m['repose_deg']))"),
    ],
    "ensemble": [
        ("md", "# An ensemble of seeds and a parameter grid\n\nEvery member (seed x parameter value) runs in one "
               "vmapped program whose member axis is sharded over all visible devices."),
        ("code", "import numpy as np, jax\nfrom jaxgran import config, ensemble\n"
                 f"cfg = config.load(None, {TINY})\n"
                 "mem = ensemble.members(cfg, seeds=3, grid={'params.gamma_s.bb': [2.0, 10.0]})\n"
                 "print(len(mem), 'members on', jax.device_count(), 'device(s)')"),
        ("code", "ens = ensemble.Ensemble(cfg, mem)\nens.run(revolutions=0.1, progress=False)\n"
                 "S_r = np.stack(ens.series['S_r'], 1)\nprint(S_r.shape, S_r[:, -1].round(3))"),
        ("code", "path = ens.save('runs/ensemble/ensemble.h5')\nfiles = ensemble.plot(path)\n"
                 "from IPython.display import Image\nImage(filename=str(files[0]), width=600)"),
    ],
    "sensitivity": [
        ("md", "# Sensitivity of drum measures to friction\n\nPathwise gradients are exact for the realised "
               "trajectory but chaos makes them grow without bound; `tangent_growth` estimates the Lyapunov "
               "exponent and the horizon up to which they can be trusted. Over longer horizons use the "
               "common-random-numbers ensemble estimator."),
        ("code", "import jaxgran\nfrom jaxgran import scenes, initial, measures, sensitivity as S\n"
                 "sc = scenes.drum(D=8.0, L=8.0, ends='periodic', dtype='float64')\nsim = jaxgran.Simulation(sc, chunk=200)\n"
                 "st = initial.settle(sim, initial.drum_initial(sc, 80, seed=2), stages=1, final_steps=200)\n"
                 "st = sim.run(st, 400)"),
        ("code", "ke = lambda s: measures.kinetic_energy(s)[0]\n"
                 "val, g = S.pathwise(sim, st, ke, 100, {'mu': 0.1, 'gamma_s.bb': 10.0, 'k_s': 500.0, 'gamma_n': 5.0})\n"
                 "val, g"),
        ("code", "diag = S.tangent_growth(sim, st, 400, window=50)\n"
                 "print(f\"lambda = {diag['lambda_per_step']:.4f} per step; pathwise gradients reliable for about "
                 "{diag['reliable_steps']:.0f} steps\")"),
        ("code", "from jaxgran import config\n"
                 "cfg = config.load(None, [\"scene.D=8.0\", \"scene.L=8.0\", \"scene.ends='periodic'\", \"initial.N=80\", "
                 "\"scene.omega=0.5\", \"run.measure_every=0.02\", \"run.settle_stages=1\", \"params.mu=0.3\"])\n"
                 "crn = S.crn_derivative(cfg, 'params.mu', h=0.15, seeds=2, measure='repose_deg', window=(0.1, 0.2))\n"
                 "print(f\"d(repose)/d(mu) = {crn['derivative']:.1f} +- {crn['stderr']:.1f} deg (2 seeds: a demo, use >= 8)\")"),
        ("md", "## A result: how big-big friction moves the radial core\n\n"
               "docs/sensitivity.md measures d<S_r>/d gamma_s^bb (S_r averaged over revolutions 5-20 of the E twin, "
               "2,350 particles) with CRN at h = 5 and h = 2.5 and a brute-force sweep over independent seeds. "
               "The study's results are committed (`docs/sensitivity/study.json`); this cell reads them with the "
               "study script's own summary (rerun or extend the study with `python experiments/sensitivity_study.py`)."),
        ("code", "import importlib.util, json, pathlib\nimport numpy as np\n"
                 "root = pathlib.Path(jaxgran.__file__).resolve().parents[1]\n"
                 "spec = importlib.util.spec_from_file_location('study', root / 'experiments' / 'sensitivity_study.py')\n"
                 "study = importlib.util.module_from_spec(spec); spec.loader.exec_module(study)\n"
                 "data = json.loads((root / 'docs' / 'sensitivity' / 'study.json').read_text())\n"
                 "summary = study.summarise(data)\nprint(study.markdown({'a': summary['a']}))"),
        ("code", "from matplotlib.figure import Figure\nfrom IPython.display import Image, display\n"
                 "fig = Figure(figsize=(8, 3.2), constrained_layout=True)\nax1, ax2 = fig.subplots(1, 2)\n"
                 "for k, (kind, c) in enumerate((('crn', 'C0'), ('crn_h2', 'C1'))):\n"
                 "    jobs = [v for n, v in data['jobs'].items() if n.startswith(f'a:{kind}:')]\n"
                 "    if not jobs:\n        continue\n"
                 "    per = np.concatenate([(np.array(j['hi']) - np.array(j['lo'])) / (2 * j['h']) for j in jobs])\n"
                 "    ax1.plot(np.full(per.size, k) + np.linspace(-0.1, 0.1, per.size), per, 'o', color=c, alpha=0.6)\n"
                 "    e = summary['a'][kind]\n"
                 "    ax1.errorbar(k + 0.25, e['derivative'], e['stderr'], fmt='s', color=c, capsize=4)\n"
                 "ax1.axhline(0, color='k', lw=0.5)\nax1.set_xticks([0, 1], ['CRN h = 5', 'CRN h = 2.5'])\n"
                 "ax1.set_ylabel('d<S_r>/d gamma_s^bb (per seed, mean +- s.e.)')\n"
                 "jobs = [v for n, v in data['jobs'].items() if n.startswith('a:brute:')]\n"
                 "if jobs:\n"
                 "    x = np.concatenate([np.repeat(j['values'], len(j['y'][0])) for j in jobs])\n"
                 "    y = np.concatenate([np.ravel(j['y']) for j in jobs])\n"
                 "    ax2.plot(x, y, 'o', alpha=0.6, label='independent seeds')\n"
                 "    b = summary['a']['brute']; xs = np.array([x.min(), x.max()])\n"
                 "    ax2.plot(xs, y.mean() + b['slope'] * (xs - x.mean()), 'k-', label=f\"slope {b['slope']:.2g} +- {b['stderr']:.1g}\")\n"
                 "    ax2.set_xlabel('gamma_s^bb'); ax2.set_ylabel('<S_r>, revolutions 5-20'); ax2.legend(fontsize=8)\n"
                 "display(fig)"),
        ("md", "## Which friction makes the bands\n\n"
               "Under the smooth-wall default the E twin forms axial bands from a mixed start. docs/sensitivity.md "
               "measures, for mu_bb, gamma_s^bb, mu_ss and the pairs' k_s, the derivative of <S_a> over revolutions "
               "30-40 and of the band onset revolution, by CRN and by brute force over independent seeds (study entries "
               "`e_*`). This cell reads the committed results with the study script's summary and shows its figure: "
               "each coefficient's effect for a 100 % change, to first order."),
        ("code", "bands = {k: v for k, v in summary.items() if k.startswith('e_')}\n"
                 "print(study.markdown(bands) if bands else 'no band-study jobs in docs/sensitivity/study.json yet')\n"
                 "for st, r in bands.items():\n"
                 "    on = r.get('onset', {}).get('crn')\n"
                 "    if on:\n"
                 "        print(f\"{st}: d onset/d theta = {on['derivative']:.3g} +- {on['stderr']:.2g} revolutions per unit \"\n"
                 "              f\"({on['censored']} of {on['members']} members without bands by revolution 40)\")\n"
                 "png = root / 'docs' / 'sensitivity' / 'sensitivity_bands.png'\n"
                 "Image(filename=str(png), width=760) if png.exists() else None"),
        ("md", "## Calibration by gradient\n\n"
               "`jaxgran calibrate` fits contact coefficients to a drum's measured angle of repose and flow speed "
               "(CRN Gauss-Newton through optax, docs/sensitivity.md). The committed study fits mu_bb and "
               "gamma_s^bb to targets made at hidden values on three variants of the small calibration drum "
               "(two slower speeds, a lower fill: the study's design step chose them, because on one drum the "
               "two coefficients move repose and speed in nearly the same proportion; "
               "`experiments/calibration_study.py`); its result:"),
        ("code", "cal = json.loads((root / 'docs' / 'sensitivity' / 'calibration.json').read_text())\n"
                 "c = cal['calibration']\n"
                 "for k in c['keys']:\n"
                 "    print(f\"{k}: {c['theta'][k]:.3f} +- {c['stderr'][k]:.3f} (hidden {cal['hidden'][k]})\"\n"
                 "          + ('' if c['determined'][k] else '  NOT determined'))\n"
                 "print('identifiability: weak direction', f\"{c['identifiability']['t']:.1f}\", 'of its standard errors from zero')\n"
                 "print(len(c['history']), 'evaluations,', f\"{c['particle_steps']:.3g}\", 'particle-steps')\n"
                 "from IPython.display import Image\nImage(filename=str(root / 'docs' / 'sensitivity' / 'calibration.png'), width=700)"),
        ("md", "A small calibration end to end (about a minute): mu_bb alone, from 0.3, to the repose angle and flow "
               "speed that jaxgran itself gives at a hidden mu_bb = 0.5 (3 seeds and 1.5 revolutions: a demo; "
               "the study uses 8-12 seeds and 4 revolutions). Each line is one evaluation with its diagnostics."),
        ("code", "from jaxgran import calibration as K\n"
                 "drum = config.load(root / 'experiments' / 'calibration_drum.toml')\n"
                 "tg = K.measure_targets(drum, {'params.mu.bb': 0.5}, ['repose_deg', 'surface_speed'], seeds=3, "
                 "window=(0.5, 2.0))\n"
                 "res = K.calibrate(drum, tg, ['params.mu.bb'], start={'params.mu.bb': 0.3}, seeds=3, window=(0.5, 2.0), "
                 "steps=3)\n"
                 "print(f\"mu_bb = {res['theta']['params.mu.bb']:.3f} +- {res['stderr']['params.mu.bb']:.3f} (hidden 0.5)\")"),
    ],
}


def main():
    for name, cells in NOTEBOOKS.items():
        nb = nbf.v4.new_notebook()
        nb.cells = [nbf.v4.new_markdown_cell(t) if k == "md" else nbf.v4.new_code_cell(t) for k, t in cells]
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
        nbf.write(nb, HERE / f"{name}.ipynb")
    print("wrote", ", ".join(NOTEBOOKS))


if __name__ == "__main__":
    main()
