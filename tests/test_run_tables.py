"""run/tables.py builds the summary and history tables pandas built before (the run path no
longer imports pandas): the same columns, types, values and nulls, checked against
pa.Table.from_pandas of pd.DataFrame(rows) and of pd.concat(frames)."""

import subprocess
import sys

import numpy as np
import pandas as pd
import pyarrow as pa

from vpbi_cli.run.tables import history_table, rows_table


def _large_strings(t: pa.Table) -> pa.Table:
    """pandas 2 gives string columns, pandas 3 large_string; run/tables.py large_string."""
    return t.cast(pa.schema([pa.field(f.name, pa.large_string()) if f.type == pa.string()
                             else f for f in t.schema]))


def _pandas_rows(rows):
    t = pa.Table.from_pandas(pd.DataFrame(rows), preserve_index=False)
    return _large_strings(t.replace_schema_metadata())


def _pandas_history(frames):
    df = pd.concat([pd.DataFrame(f) for f in frames], ignore_index=True)
    return pa.Table.from_pandas(df, preserve_index=False).replace_schema_metadata()


def test_summary_rows_as_pandas_made_them():
    """Rows as run/solve makes them: ints (case_id, realization), floats and NaN, numpy
    scalars, string axes and statuses, a failed row that lacks the peaks (NaN-filled by
    _fail) and one that lacks a column altogether (an int column with a gap), inf, bools."""
    ok = {"case_id": 0, "realization": 1, "vehicle.model": "quarter_car", "span": 20.0,
          "status": "ok", "max_x": 1.5, "daf": np.float64(1.2), "n": 3, "flag": True}
    failed = {"case_id": 1, "realization": 0, "vehicle.model": "sprung_mass", "span": 30.0,
              "status": "failed: singular", "max_x": float("nan"), "daf": np.nan,
              "flag": False}
    late = {"case_id": 2, "realization": 2, "span": np.inf, "status": "ok", "max_x": -0.0,
            "daf": 2, "n": 4, "flag": np.True_, "extra": "x"}
    turned = dict(reversed(list(ok.items())))  # the same keys, another order
    for rows in ([ok], [ok, failed], [failed, ok, late], [late, ok], [ok, ok, failed],
                 [ok, turned], [turned, ok, ok]):
        new = rows_table(rows)
        assert new.equals(_pandas_rows(rows)), (new.schema, _pandas_rows(rows).schema)
        assert new.schema.names == list(pd.DataFrame(rows).columns)


def test_random_rows_as_pandas_made_them():
    rng = np.random.default_rng(3)
    kinds = [lambda: int(rng.integers(-5, 5)), lambda: float(rng.normal()),
             lambda: float("nan"), lambda: str(rng.choice(["a", "b"])), lambda: None]
    for _ in range(200):
        cols = {f"c{j}": int(rng.integers(0, 4)) for j in range(int(rng.integers(1, 6)))}
        rows = []
        for _ in range(int(rng.integers(1, 6))):
            row = {}
            for name, kind in cols.items():
                if rng.random() < 0.8:
                    # a column's values of one kind (NaN among floats or strings, as runs
                    # have), an int column now and then with a float
                    v = kinds[kind]()
                    if kind == 1 and rng.random() < 0.2:
                        v = float("nan")
                    if kind == 3 and rng.random() < 0.2:
                        v = float("nan")
                    row[name] = v
            if rng.random() < 0.3:  # the same keys in another order (a value per key)
                row = {k: row[k] for k in rng.permutation(list(row))}
            rows.append(row)
        if not any(rows):
            continue
        if any(v is None for r in rows for v in r.values()):
            continue  # run rows carry no None
        assert rows_table(rows).equals(_pandas_rows(rows)), rows


def test_history_frames_as_pandas_concat_made_them():
    """Frames of one batch: int case_id, float channels, NaN channels (a rigid pavement's
    deformation), and a frame that lacks a column another has (a second vehicle)."""
    a = {"case_id": np.full(3, 0, dtype=np.int64), "t": np.arange(3) * 0.1,
         "w": np.array([0.0, 1.0, np.nan]), "pavement_deformation": np.full(3, np.nan)}
    b = {"case_id": np.full(2, 1, dtype=np.int64), "t": np.arange(2) * 0.1,
         "w": np.array([2.0, -0.0]), "w_v2": np.array([5.0, 6.0]),
         "pavement_deformation": np.array([1e-3, 2e-3])}
    for frames in ([a], [a, b], [b, a], [b]):
        assert history_table(frames).equals(_pandas_history(frames))
    assert history_table([]) is None


def test_a_run_does_not_import_pandas(tmp_path):
    """`vpbi run` end to end (plan, kernels, parts, merge, the DAF check) without pandas
    in the process: 0.28 s of every run and worker's start."""
    case = tmp_path / "c.toml"
    case.write_text('[study]\nname = "t"\n[bridge]\nspan = 20.0\nmodes = 4\n'
                    '[roughness]\nclass = "B"\n[solver]\ndt = 0.002\n'
                    '[sweep]\nspeed_kmh = [40.0, 80.0]\n')
    code = ("import sys; from vpbi_cli.cli import main; sys.argv = ['vpbi', 'run', "
            f"{str(case)!r}, '--out', {str(tmp_path / 'o')!r}, '-q']\n"
            "try:\n    main()\nexcept SystemExit as e:\n    assert e.code in (0, None), e.code\n"
            "assert 'pandas' not in sys.modules, 'pandas imported'\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    s = pd.read_parquet(tmp_path / "o" / "summary.parquet")
    assert list(s["status"]) == ["ok", "ok"]


def test_float_column_reads_nulls_as_nan():
    """run/tables.float_column (the DAF check reads the summary with it): float and int
    columns, nulls, several chunks and a sliced chunk (an offset into its buffers)."""
    from vpbi_cli.run.tables import float_column

    f = pa.chunked_array([pa.array([1.0, None, 3.0]), pa.array([None, 5.5])])
    np.testing.assert_array_equal(float_column(f), [1.0, np.nan, 3.0, np.nan, 5.5])
    i = pa.chunked_array([pa.array([4, 5, 6, 7]).slice(1, 2)])
    np.testing.assert_array_equal(float_column(i), [5.0, 6.0])
    s = pa.chunked_array([pa.array([None, 2.0, None, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]).slice(3)])
    np.testing.assert_array_equal(float_column(s), [4.0, 5.0, 6.0, 7.0, 8.0, 9.0])
    assert float_column(pa.chunked_array([], pa.float64())).size == 0
    i32 = pa.chunked_array([pa.array([1, None, 3], pa.int32())])
    np.testing.assert_array_equal(float_column(i32), [1.0, np.nan, 3.0])
    np.testing.assert_array_equal(float_column(pa.chunked_array([pa.nulls(2)])), [np.nan] * 2)


def test_none_and_nan_are_missing_and_other_values_are_refused():
    """None is a missing value (a float column's null, as pandas made it); NaN among
    booleans or strings too (pandas' object column: bool or string with nulls); a value
    that is neither number nor string, or strings mixed with numbers, is a TypeError, not
    a column of text."""
    import pytest

    rows = [{"a": None, "b": True, "c": "ok"}, {"a": 1.5, "b": float("nan"), "c": np.nan},
            {"a": 2, "b": np.False_, "c": "failed: x"}]
    t = rows_table(rows)
    assert t.schema.types == [pa.float64(), pa.bool_(), pa.large_string()]
    assert t.column("a").to_pylist() == [None, 1.5, 2.0]
    assert t.column("b").to_pylist() == [True, None, False]
    assert t.column("c").to_pylist() == ["ok", None, "failed: x"]
    assert t.equals(_pandas_rows(rows))
    for bad in ([{"x": "auto"}, {"x": 4.0}], [{"x": object()}], [{"x": True}, {"x": 3}]):
        with pytest.raises(TypeError):
            rows_table(bad)
