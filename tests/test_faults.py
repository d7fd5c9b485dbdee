"""The fault-injection suite finds no silent wrong read and no traceback on a few random
cases (the full suite: python -m jaxgran.harness.faults, docs/reliability.md)."""
import random

from jaxgran.harness import faults as F


def test_random_damage_is_refused_in_one_line_or_changes_nothing(tmp_path):
    ref = F.make_run(tmp_path / "reference", revolutions=0.03)
    rows = F.damage_cases(ref, 30, random.Random(11), tmp_path)
    bad = [r for r in rows if r["outcome"] not in ("refused", "unchanged")]
    assert not bad, bad
    refused = {r["file_kind"] for r in rows if r["outcome"] == "refused"}
    assert refused == {"run.h5", "records", "snapshots"}, rows     # damage to every kind of file is seen


def test_a_flipped_byte_in_the_data_is_caught_by_the_digest(tmp_path):
    """The worst case, made on purpose: one bit of one series value (not HDF5 metadata)."""
    import h5py
    import numpy as np
    from jaxgran import io
    ref = F.make_run(tmp_path / "r", revolutions=0.02)
    seg = io.records_path(ref, 0)
    with h5py.File(seg, "r+") as f:          # an in-place edit that keeps the file valid HDF5
        a = f["series/S_a"][()]
        a[0] = np.nextafter(a[0], np.inf)
        f["series/S_a"][...] = a
    io.seal(seg)                             # and its seal redone: only the digest inside can tell
    try:
        io.read_run(ref)
    except io.RunFileError as e:
        assert "records" in str(e) and "checksum" in str(e) and "checkpoint are not affected" in str(e)
    else:
        raise AssertionError("a changed series value was read without a word")


def test_files_swapped_in_from_another_run_are_refused(tmp_path):
    """The swap generator: a run.h5, records segment or snapshot of a run of another seed copied
    over the run's own (its digest intact, so only the run's identity can tell)."""
    ref = F.make_run(tmp_path / "reference", revolutions=0.03)
    other = F.make_run(tmp_path / "other", revolutions=0.03, seed=4)
    rng = random.Random(5)
    rows = []
    while len({r["file_kind"] for r in rows}) < 3 and len(rows) < 60:
        rows += [r for r in F.damage_cases(ref, 6, rng, tmp_path, other=other) if r["kind"] == "swap"]
    assert rows and all(r["outcome"] == "refused" for r in rows), rows
    assert {r["file_kind"] for r in rows} == {"run.h5", "records", "snapshots"}


def test_a_sealed_file_is_checked_before_hdf5_parses_it(tmp_path, monkeypatch):
    """Some damaged headers send libhdf5 into an endless loop at the first attribute read (the
    fault suite found one: `read_run` never returned).  Every file now carries a seal (the SHA-256
    of its HDF5 image, in a block before it) that is checked with plain Python first: a damaged
    sealed file is refused without HDF5 ever opening it."""
    import h5py
    from jaxgran import io
    ref = F.make_run(tmp_path / "r", revolutions=0.02)
    for f in (ref / "run.h5", io.records_path(ref, 0), io.snapshot_path(ref, 0)):
        assert f.read_bytes().startswith(io.SEAL)
    data = bytearray((ref / "run.h5").read_bytes())
    data[3000] ^= 0x10                        # inside the HDF5 image
    (ref / "run.h5").write_bytes(bytes(data))

    def never(*a, **k):
        raise AssertionError("HDF5 opened a file whose seal does not match")
    monkeypatch.setattr(h5py, "File", never)
    try:
        io.read_run(ref)
    except io.RunFileError as e:
        assert "seal" in str(e) and "\n" not in str(e)
    else:
        raise AssertionError("a damaged sealed file was read")


def test_the_grid_generator_finds_no_grid_that_drops_its_values():
    """The fault suite's grid cases (random keys of every section, random second values), checked on
    the members and groups: each grid is honoured (programs of their own, or stacked parameters that
    differ) or refused in one line; and the check itself flags a grid whose members share one program
    with equal parameters."""
    import random
    from jaxgran.harness import faults as F
    rows = F.grid_cases(25, random.Random(3), log=lambda m: None)
    assert {r["outcome"] for r in rows} <= {"honoured", "refused"}, [r for r in rows if r["outcome"] not in
                                                                    ("honoured", "refused")]
    assert sum(r["outcome"] == "honoured" for r in rows) >= 15
    # a sweep that grouped members on the scene alone (the old bug) is caught as SILENT
    from jaxgran import ensemble as E
    real = E.groups
    try:
        E.groups = lambda mem: [list(mem)]
        rows = F.grid_cases(25, random.Random(3), log=lambda m: None)
    finally:
        E.groups = real
    assert any(r["outcome"] == "SILENT" and r["what"].startswith("--grid run.") for r in rows)
