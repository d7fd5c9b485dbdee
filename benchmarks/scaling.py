"""Cost against N (drum D = 30, L from 15 to 480) and against ensemble size.

    python benchmarks/scaling.py [--quick]      # JSON lines, one per case

N-scaling: float32 and float64 at L = 15, 60, 240 (and 480 without --quick), about
2,300 to 75,000 particles.  Batch scaling: L = 15 (about 2,300 particles) with B = 1, 2,
4, 8 members in one vmapped program, against B times the single-member cost."""
import argparse
import json

from jaxgran import bench


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    Ls = (15.0, 60.0, 240.0) if a.quick else (15.0, 60.0, 240.0, 480.0)
    for dtype in ("float32", "float64"):
        for L in Ls:
            row = bench.run_case(name=f"drum_L{L:g}", dtype=dtype, L=L, steps=500, warmup=300, chunk=100)
            print(json.dumps(row), flush=True)
    for B in (1, 2, 4, 8):
        row = bench.run_case(name="drum_batch", dtype="float32", L=15.0, steps=300, warmup=200, chunk=100, batch=B)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
