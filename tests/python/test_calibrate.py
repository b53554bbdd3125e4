"""calibrate: the calibration of `srtc calibrate` (pipeline::calibrate), file for file."""
import os

import numpy as np
import pytest

import srtc


def _same_datasets(a_path, b_path):
    a, b = srtc.read_hdf5(a_path), srtc.read_hdf5(b_path)
    assert sorted(a["datasets"]) == sorted(b["datasets"])
    for name, x in a["datasets"].items():
        y = b["datasets"][name]
        if isinstance(x, dict):  # sparse (CSC)
            for k in ("data", "indices", "indptr"):
                np.testing.assert_array_equal(x[k], y[k], err_msg=name)
            assert tuple(x["shape"]) == tuple(y["shape"]), name
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)
    # The same attributes apart from the time and the revision of the build.
    skip = {"created_utc", "git_revision"}
    ra = {k: v for k, v in dict(a["attributes"][""]).items() if k not in skip}
    rb = {k: v for k, v in dict(b["attributes"][""]).items() if k not in skip}
    assert ra == rb


def test_calibrate_writes_the_cli_calibration(cli, tiny, calibration):
    out = cli.path("cal_py")
    report = srtc.calibrate(tiny, out)
    assert report["ok"] and report["calibration_pupil"] == "envelope"
    assert [s["name"] for s in report["stages"]] == ["im", "reconstructor", "basis", "fitting"]
    assert all(s["run"] and s["time_s"] >= 0 for s in report["stages"])
    assert report["n_signals"] > 0 and report["n_modes"] > 0
    assert report["calibration_hash"] == tiny.calibration_hash()
    files = sorted(os.listdir(calibration))
    assert sorted(os.listdir(out)) == files
    for f in files:
        if f.endswith(".h5"):
            _same_datasets(os.path.join(calibration, f), os.path.join(out, f))
    # The CM of the Python calibration equals the one of the CLI's, bit for bit.
    a = srtc.CmUpdater(tiny, calibration).update(9.0).copy()
    b = srtc.CmUpdater(tiny, out).update(9.0).copy()
    np.testing.assert_array_equal(a, b)


def test_calibrate_refuses_a_bad_output_folder(cli, tiny):
    blocker = cli.path("not_a_folder")
    with open(blocker, "w") as f:
        f.write("a file")
    with pytest.raises(srtc.Error):
        srtc.calibrate(tiny, os.path.join(blocker, "cal"))
