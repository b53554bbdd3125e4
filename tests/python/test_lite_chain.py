"""The whole metis-lite chain from Python (issue 13): the angle-table calibration, a CM at 17 deg
and its validation, each equal to the CLI's files and summary for the same configuration, bit for
bit (the calibration's and the CM's datasets) and number for number (the validation). A few
minutes on 2 cores: the 31-entry table is built twice, once per side."""
import json
import os
import pathlib

# FFTW_ESTIMATE plans here and in the CLI (README, "Bit-reproducible runs"), before the first plan.
os.environ["SRTC_FFT_PLANNING"] = "estimate"

import numpy as np  # noqa: E402

import srtc  # noqa: E402

LITE = pathlib.Path(__file__).resolve().parents[2] / "examples" / "metis-lite.yaml"



def _same_h5(a_path, b_path):
    a, b = srtc.read_hdf5(a_path), srtc.read_hdf5(b_path)
    assert sorted(a["datasets"]) == sorted(b["datasets"]), a_path
    for name, x in a["datasets"].items():
        y = b["datasets"][name]
        if isinstance(x, dict):
            for k in ("data", "indices", "indptr"):
                np.testing.assert_array_equal(x[k], y[k], err_msg=f"{a_path}: {name}")
        else:
            np.testing.assert_array_equal(x, y, err_msg=f"{a_path}: {name}")


def test_the_lite_chain_from_python_equals_the_cli(cli):
    # The example with a shorter validation (not part of the calibration hash), written out resolved.
    d = srtc.load_config(str(LITE)).to_dict()
    d["validation"]["n_frames"] = 200
    d["validation"]["warmup_frames"] = 50
    with open(cli.path("lite.yaml"), "w") as f:
        f.write(srtc.config_from_dict(d).to_yaml())
    config = srtc.load_config(cli.path("lite.yaml"))
    assert config.to_dict()["calibration"]["pupil"] == "table"

    cli.run("calibrate", "lite.yaml", "--out", "cal_cli")
    cli.run("cm", "lite.yaml", "--calibration", "cal_cli", "--rotation-deg", "17", "--out", "cm_cli.h5")
    r = cli.run("validate", "lite.yaml", "--cm", "cm_cli.h5", "--calibration", "cal_cli", "--out", "val_cli",
                check=False)
    assert r.returncode in (0, 6), r.stderr

    report = srtc.calibrate(config, cli.path("cal_py"))
    assert report["ok"] and report["calibration_pupil"] == "table"
    u = srtc.CmUpdater(config, cli.path("cal_py"))
    u.update(17.0)
    u.write(cli.path("cm_py.h5"))
    got = srtc.validate(config, cli.path("cm_py.h5"), cli.path("cal_py"))

    files = sorted(p for p in os.listdir(cli.path("cal_cli")) if p.endswith(".h5"))
    assert files == sorted(p for p in os.listdir(cli.path("cal_py")) if p.endswith(".h5"))
    for f in files:
        _same_h5(cli.path("cal_cli", f), cli.path("cal_py", f))
    entries = sorted(os.listdir(cli.path("cal_cli", "table")))
    assert len(entries) == 31 and entries == sorted(os.listdir(cli.path("cal_py", "table")))  # 0:30:1 deg
    for f in entries:
        _same_h5(cli.path("cal_cli", "table", f), cli.path("cal_py", "table", f))
    _same_h5(cli.path("cm_cli.h5"), cli.path("cm_py.h5"))
    with open(cli.path("val_cli", "summary.json")) as f:
        expected = json.load(f)
    for key in ("passed", "strehl_peak", "wavefront_rms_nm", "tt_jitter_wf_mas", "max_petal_piston_rms_nm",
                "petal_piston_rms_nm"):
        assert got[key] == expected[key], key
    np.testing.assert_array_equal(got["time_series"]["strehl"], np.asarray(expected["time_series"]["strehl"]))
