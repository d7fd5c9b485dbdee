"""Cost against N (drum D = 30, L from 15 to 640) and against ensemble size.

    python benchmarks/scaling.py [--quick]      # JSON lines, one per case
    python benchmarks/scaling.py --lengths 640 --dtypes float32 --batches ''   # ~100,000 particles only

N-scaling: float32 and float64 at L = 15, 60, 240 (and 480 without --quick), about
2,300 to 75,000 particles (L = 640 is about 100,000).  Batch scaling: L = 15 (about
2,300 particles) with B = 1, 2, 4, 8 members in one vmapped program, against B times
the single-member cost."""
import argparse
import json

from jaxgran.harness import bench


def _floats(s):
    return [float(x) for x in s.split(",") if x.strip()]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--lengths", help="comma-separated drum lengths L (default 15,60,240[,480])")
    ap.add_argument("--dtypes", default="float32,float64")
    ap.add_argument("--batches", default="1,2,4,8", help="ensemble sizes at L = 15 ('' for none)")
    a = ap.parse_args()
    Ls = _floats(a.lengths) if a.lengths else ([15.0, 60.0, 240.0] if a.quick else [15.0, 60.0, 240.0, 480.0])
    for dtype in [d for d in a.dtypes.split(",") if d]:
        for L in Ls:
            row = bench.run_case(name=f"drum_L{L:g}", dtype=dtype, L=L, steps=500, warmup=300, chunk=100)
            print(json.dumps(row), flush=True)
    for B in [int(b) for b in _floats(a.batches)]:
        row = bench.run_case(name="drum_batch", dtype="float32", L=15.0, steps=300, warmup=200, chunk=100, batch=B)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    # a script is its own process: its own float64 analysis needs 64-bit JAX (jaxgran does not switch it)
    __import__("jax").config.update("jax_enable_x64", True)
    main()
