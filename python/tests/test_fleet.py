"""Fleets from Python: calibrate_many gives the CLI's table value for value (a pyarrow Table),
history the CLI's history, and the Dask route on a LocalCluster of two worker processes the same
table again."""

import json
import os
import subprocess

import numpy as np
import pytest

import magcal

pa = pytest.importorskip("pyarrow")
pcsv = pytest.importorskip("pyarrow.csv")


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """Six devices, two logs each a month apart; device 3's offset moved by 4 % of B; one bad log."""
    root = tmp_path_factory.mktemp("fleet")
    rng = np.random.default_rng(7)
    for device in range(6):
        (root / f"dev{device}").mkdir()
        # The device's sensor (its seed's truth), turned anew each month.
        truth = magcal.simulate(samples=10, seed=100 + device).truth
        shape = np.linalg.inv(truth.matrix)
        for month in (1, 2):
            turned = magcal.simulate(duration=12.0, rotation=0.5, rate=50.0, seed=10 * device + month)
            samples = (truth.field * turned.directions) @ shape.T + truth.offset + rng.normal(0, 0.5, turned.directions.shape)
            if device == 3 and month == 2:
                samples += 0.04 * truth.field * np.array([0.6, 0.8, 0.0])
            text = "mx (nT),my (nT),mz (nT)\n" + "\n".join(",".join(repr(float(v)) for v in row) for row in samples) + "\n"
            (root / f"dev{device}" / f"2026-0{month}-01.csv").write_text(text)
    (root / "dev5" / "2026-03-01.csv").write_bytes(b"\x00\x01 not a log")
    return root


PATTERN = r"(?P<device>dev\d+)/(?P<date>\d{4}-\d{2}-\d{2})"


def test_calibrate_many_is_the_clis_table_and_history(fleet, cli, tmp_path):
    table = magcal.calibrate_many(fleet, device_from=PATTERN, jobs=2)
    assert isinstance(table, pa.Table) and table.num_rows == 13
    out = tmp_path / "t.csv"
    subprocess.run([cli, "calibrate", str(fleet), "--table", str(out), "--device-from", PATTERN, "-q"], check=True)
    text_columns = [f.name for f in table.schema if pa.types.is_string(f.type)]
    convert = pcsv.ConvertOptions(column_types={n: pa.string() for n in text_columns}, strings_can_be_null=True)
    theirs = pcsv.read_csv(out, convert_options=convert).select(table.column_names)
    for name in table.column_names:
        mine, cli_column = table[name].to_pylist(), theirs[name].to_pylist()
        if name in text_columns:
            assert [v or None for v in mine] == [v or None for v in cli_column], name
        else:
            assert [(None if v is None or v != v else v) for v in mine] == cli_column, name
    statuses = table["status"].to_pylist()
    assert statuses.count("failed") == 1 and table["reason"].to_pylist()[statuses.index("failed")]
    devices = magcal.history(table)
    cli_history = json.loads(subprocess.run([cli, "history", str(out), "--json"], check=True,
                                            capture_output=True, text=True).stdout)
    assert devices == cli_history
    changed = [d["device"] for d in devices if d["changed"]]
    assert changed == ["dev3"], changed
    assert devices[0]["changes"][0]["what"] == "offset"


def test_the_dask_route_gives_the_same_table(fleet):
    distributed = pytest.importorskip("dask.distributed")
    import magcal.dask

    local = magcal.calibrate_many(fleet, device_from=PATTERN)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            remote = magcal.dask.calibrate_many(fleet, client=client, logs_per_task=3, device_from=PATTERN)
    assert remote.num_rows == local.num_rows
    assert remote.equals(local), (remote.to_pydict(), local.to_pydict())


def test_bad_arguments(fleet):
    with pytest.raises(ValueError, match="device_from=.*not a regular expression"):
        magcal.calibrate_many(fleet, device_from="(")
    with pytest.raises(magcal.LogError, match="matches no file"):
        magcal.calibrate_many(os.path.join(str(fleet), "nothing*.csv"))
    with pytest.raises(ValueError, match="has no column"):
        magcal.history({"path": []})
