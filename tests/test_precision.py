"""Importing jaxgran changes nothing global; its entry points bring their own 64-bit types.

Each check runs in a fresh interpreter, as a user's notebook would, because this test
process has x64 switched on for the test code (conftest.py)."""
import json
import subprocess
import sys
import textwrap

import pytest


def _fresh(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


RUN = """
    import json, numpy as np, jax, jax.numpy as jnp
    {pre}
    import jaxgran as jg
    from jaxgran import scenes
    flag_after_import = bool(jax.config.jax_enable_x64)
    user = str(jnp.asarray([1.0]).dtype)
    out = {{}}
    for dtype in ("float32", "float64"):
        sc = scenes.drum(D=8, L=8, dtype=dtype)
        sim = jg.Simulation(sc, chunk=50)
        ini = jg.initial.drum_initial(sc, 60, seed=3)
        st = sim.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species)
        s = sim.run(st, 150)
        m = jg.measures.make_measure(sc)(s)
        out[dtype] = dict(pos=np.asarray(s.position).tolist(), dtype=str(s.position.dtype),
                          S_a=float(m["S_a"]))
    print(json.dumps(dict(flag=flag_after_import, flag_end=bool(jax.config.jax_enable_x64), user=user, **out)))
"""


def test_import_and_runs_leave_x64_off_and_match_a_global_x64_process():
    off = _fresh(RUN.format(pre=""))
    on = _fresh(RUN.format(pre="jax.config.update('jax_enable_x64', True)"))
    assert off["flag"] is False and off["flag_end"] is False and off["user"] == "float32"
    assert on["flag"] is True
    for dt in ("float32", "float64"):
        assert off[dt]["dtype"] == dt            # a float64 scene really is float64 without global x64
        # the same program either way: bit-identical trajectories
        assert off[dt]["pos"] == on[dt]["pos"], dt
        assert off[dt]["S_a"] == on[dt]["S_a"] or (off[dt]["S_a"] != off[dt]["S_a"])


def test_cli_leaves_the_callers_process_as_it_was(tmp_path):
    r = _fresh(f"""
        import json, jax
        from jaxgran import cli
        rc = cli.main(["run", "--out", {str(tmp_path / 'r')!r}, "--set", "initial.N=150", "--set", "scene.D=8",
                       "--set", "scene.L=8", "--set", "scene.ends=periodic", "--set", "run.revolutions=0.02",
                       "--set", "run.measure_every=0.02", "--set", "run.checkpoint_every=0.02",
                       "--set", "run.snapshot_every=0.02", "--set", "scene.dtype=float64", "--no-plots", "--quiet"])
        print(json.dumps(dict(rc=rc, flag=bool(jax.config.jax_enable_x64))))
    """)
    assert r == dict(rc=0, flag=False)


def test_private_int64_code_traced_without_x64_refuses_in_words():
    r = _fresh("""
        import json, jax, jax.numpy as jnp
        from jaxgran.neighbours import sort_with_index
        try:
            jax.jit(lambda k: sort_with_index(k, 1 << 40)[0])(jnp.arange(5))
            print(json.dumps(dict(msg=None)))
        except RuntimeError as e:
            print(json.dumps(dict(msg=str(e))))
    """)
    assert r["msg"] and "64-bit" in r["msg"] and "enable_x64" in r["msg"]


@pytest.mark.parametrize("what", ["scene", "params"])
def test_float64_outside_the_entry_points_refuses_instead_of_giving_float32(what):
    r = _fresh(f"""
        import json
        from jaxgran import scenes
        sc = scenes.drum(D=8, L=8, dtype="float64")
        try:
            sc.jdtype if {what!r} == "scene" else sc.params.astype("float64")
            print(json.dumps(dict(msg=None)))
        except RuntimeError as e:
            print(json.dumps(dict(msg=str(e))))
    """)
    assert r["msg"] and "float64" in r["msg"]


def test_measure_functions_keep_float64_inputs_float64_without_global_x64():
    r = _fresh("""
        import json, numpy as np, jax
        from jaxgran import measures
        pos = np.random.default_rng(0).normal(size=(50, 3))
        sp = np.r_[np.zeros(25, int), np.ones(25, int)]
        v = measures.radial_segregation(pos, sp, 2)
        print(json.dumps(dict(dtype=str(v.dtype), flag=bool(jax.config.jax_enable_x64))))
    """)
    assert r == dict(dtype="float64", flag=False)
