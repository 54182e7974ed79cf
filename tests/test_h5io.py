import h5py
import numpy as np
import pytest

from preprocess.utils import h5io
from preprocess.utils.errors import DataError


def test_pair_key_orders_and_names():
    assert h5io.pair_key("000042", "000041") == "000041/000042"
    assert h5io.pair_key("000041", "000042") == "000041/000042"
    assert h5io.pair_key("9", "10") == "9/10"  # numeric, not lexicographic
    assert h5io.pair_key("0000000009", "0000000010") == "0000000009/0000000010"
    with pytest.raises(ValueError):
        h5io.pair_key("000001", "000001")


def test_snippet_pairs():
    ids = [f"{t:06d}" for t in range(5)]
    assert h5io.snippet_pairs(ids, 3) == [(ids[0], ids[1]), (ids[1], ids[2]), (ids[2], ids[3]), (ids[3], ids[4])]
    p5 = h5io.snippet_pairs(ids, 5)
    assert len(p5) == 7 and (ids[0], ids[2]) in p5 and len(set(p5)) == len(p5)
    with pytest.raises(ValueError):
        h5io.snippet_pairs(ids, 4)


def test_pair_roundtrip_flips_to_requested_order(tmp_path):
    res = dict(
        matches=np.array([[1, 5], [2, 7]]),
        inliers=np.array([True, False]),
        F=np.arange(9.0).reshape(3, 3),
        sampson=np.array([0.1, 3.0]),
        verified=True,
        reason="",
    )
    with h5io.atomic_h5(tmp_path / "m.h5", {"a": 1}, "abc", "matches") as f:
        h5io.write_pair(f, "000002", "000001", res)  # given high -> low: stored low -> high
    with h5io.open_cache(tmp_path / "m.h5", "matches") as f:
        assert h5io.pair_keys(f) == [("000001", "000002")]
        lo_hi = h5io.read_pair(f, "000001", "000002")
        hi_lo = h5io.read_pair(f, "000002", "000001")
        assert h5io.settings_of(f) == {"a": 1} and f.attrs["code_version"] == "abc"
    np.testing.assert_array_equal(lo_hi["matches"], [[5, 1], [7, 2]])
    np.testing.assert_array_equal(lo_hi["F"], res["F"].T)
    np.testing.assert_array_equal(hi_lo["matches"], res["matches"])
    np.testing.assert_array_equal(hi_lo["F"], res["F"])


def test_interrupted_write_leaves_previous_file(tmp_path):
    path = tmp_path / "f.h5"
    with h5io.atomic_h5(path, {}, "v1", "features") as f:
        f.attrs["marker"] = "old"
    with pytest.raises(RuntimeError):
        with h5io.atomic_h5(path, {}, "v2", "features") as f:
            f.attrs["marker"] = "new"
            raise RuntimeError("killed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.h5"]  # the temporary file is gone
    with h5io.open_cache(path, "features") as f:
        assert f.attrs["marker"] == "old"


def test_two_writers_of_one_output_do_not_clobber_each_other(tmp_path):
    """Two runs writing the same cache at once (after ``snakemake --unlock``) each write a temporary file of
    their own: the one that fails removes only its own, the finished file of the other stays."""
    path = tmp_path / "f.h5"
    with pytest.raises(RuntimeError):
        with h5io.atomic_h5(path, {}, "a", "features") as fa:
            with h5io.atomic_h5(path, {}, "b", "features") as fb:
                fb.attrs["marker"] = "b"
                names = {fa.filename, fb.filename}
            assert len(names) == 2
            raise RuntimeError("the first run is killed after the second finished")
    with h5io.open_cache(path, "features") as f:
        assert f.attrs["marker"] == "b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.h5"]


def test_a_locked_cache_is_reported_as_locked_not_as_corrupt(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "f.h5"
    with h5io.atomic_h5(path, {}, "a", "features"):
        pass
    # another process holds the file open for writing (HDF5's file lock), as a concurrent run would
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"import h5py, time; f = h5py.File({str(path)!r}, 'a'); print('x', flush=True); time.sleep(30)",
        ],
        stdout=subprocess.PIPE,
    )
    try:
        holder.stdout.readline()
        with pytest.raises(DataError, match="locked by another process"):
            h5io.open_cache(path, "features")
    finally:
        holder.kill()


def test_unfinished_truncated_and_wrong_schema_are_refused(tmp_path):
    p = tmp_path / "x.h5"
    with h5py.File(p, "w") as f:
        f.attrs.update(kind="features", schema_version=h5io.SCHEMA_VERSION, complete=False)
    with pytest.raises(DataError, match="not completely written"):
        h5io.open_cache(p, "features")
    with h5py.File(p, "w") as f:
        f.attrs.update(kind="features", schema_version=0, complete=True)
    with pytest.raises(DataError, match="schema version 0"):
        h5io.open_cache(p, "features")
    with h5py.File(p, "w") as f:
        f.attrs.update(kind="matches", schema_version=h5io.SCHEMA_VERSION, complete=True)
        f.create_dataset("pad", data=np.zeros(100000))
    with pytest.raises(DataError, match="expected 'features'"):
        h5io.open_cache(p, "features")
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 3])
    with pytest.raises(DataError, match="truncated or corrupt"):
        h5io.open_cache(p, "matches")


def test_read_array_equals_h5pys_high_level_read(tmp_path):
    """The low-level whole-dataset read gives the same values and dtype as ``f[path][()]``: booleans (the
    inlier masks), empty arrays (a pair without matches), scalars and float64 matrices."""
    values = dict(
        b=np.array([True, False, True]),
        e=np.zeros((0, 2), np.int32),
        s=np.float64(3.5),
        F=np.random.default_rng(0).normal(size=(3, 3)),
        u=np.arange(256, dtype=np.uint8).reshape(2, 128),
    )
    with h5py.File(tmp_path / "a.h5", "w") as f:
        for k, v in values.items():
            f[f"g/{k}"] = v
    with h5py.File(tmp_path / "a.h5", "r") as f:
        for k, v in values.items():
            a = h5io.read_array(f, f"g/{k}")
            assert a.dtype == f[f"g/{k}"].dtype and a.shape == np.shape(v)
            np.testing.assert_array_equal(a, v)
