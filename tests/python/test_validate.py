"""validate: the closed loop of `srtc validate`, its summary equal to the CLI's number for number."""
import json
import os

# FFTW_ESTIMATE plans in this process and in the CLI it starts (README, "Bit-reproducible runs"),
# set before the first plan: the same loop then rounds the same way in both.
os.environ["SRTC_FFT_PLANNING"] = "estimate"

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import srtc  # noqa: E402

SHORT = "validation:\n  n_frames: 60\n  warmup_frames: 20\n"


@pytest.fixture(scope="module")
def short(cli, calibration):
    with open(cli.path("tiny.yaml")) as f:
        text = f.read()
    with open(cli.path("tiny_short.yaml"), "w") as f:
        f.write(text + SHORT)
    cli.run("cm", "tiny_short.yaml", "--calibration", "cal", "--rotation-deg", "0", "--out", "cm_val.h5")
    return srtc.load_config(cli.path("tiny_short.yaml"))


def test_validate_equals_the_cli_summary(cli, short):
    r = cli.run("validate", "tiny_short.yaml", "--cm", "cm_val.h5", "--calibration", "cal", "--out", "val_cli",
                "--dump-residuals", "res_cli.fits", check=False)
    assert r.returncode in (0, 6), r.stderr  # passed, or failed its gates (exit 6): both write the sheet
    with open(cli.path("val_cli", "summary.json")) as f:
        expected = json.load(f)
    got = srtc.validate(short, cli.path("cm_val.h5"), cli.path("cal"), out_dir=cli.path("val_py"),
                        dump_residuals=cli.path("res_py.fits"))
    for key in ("passed", "strehl_peak", "strehl_wavefront", "wavefront_rms_nm", "tt_jitter_wf_mas",
                "tt_jitter_psf_mas", "max_petal_piston_rms_nm", "petal_piston_rms_nm", "petal_piston_with_tt_rms_nm",
                "open_loop_rms_nm"):
        assert got[key] == expected[key], key
    for key in ("strehl", "tip_mas", "tilt_mas", "petal_piston_nm", "petal_piston_tt_removed_nm"):
        np.testing.assert_array_equal(got["time_series"][key], np.asarray(expected["time_series"][key]), err_msg=key)
    assert got["time_series"]["strehl"].shape == (40,)
    # One run record (pipeline::validation_record): every key but the paths, value for value.
    paths = ("config", "cm", "out_dir", "dump_residuals", "dump_pupil")
    cli_run = {k: v for k, v in expected["run"].items() if k not in paths}
    py_run = {k: v for k, v in got["run"].items() if k not in paths}
    assert py_run == cli_run
    for key in ("config_hash", "calibration_hash", "magnitude", "noise", "frame_rate_hz", "rotation_deg",
                "rotation_source", "cm_kind", "n_modes", "n_signals", "n_actuators"):
        assert key in py_run, key
    assert py_run["cm_kind"] == "modal" and py_run["rotation_source"] == "the CM's angle"
    assert got["run"]["out_dir"] == cli.path("val_py") and got["run"]["cm"] == cli.path("cm_val.h5")
    # The residual dump: the CLI's cube plane for plane, its pupil, the keys srtc analyze reads.
    (cube_cli, h_cli), (cube_py, h_py) = srtc.read_fits_cube(cli.path("res_cli.fits")), srtc.read_fits_cube(
        cli.path("res_py.fits"))
    np.testing.assert_array_equal(cube_py, cube_cli)
    assert cube_py.shape[0] == 40
    for key in ("BUNIT", "PIXSCALE", "WAVELEN", "FRATE", "WARMUP", "CFGHASH"):
        assert h_py[key] == h_cli[key], key
    np.testing.assert_array_equal(srtc.read_fits_image(cli.path("res_py_pupil.fits")).data,
                                  srtc.read_fits_image(cli.path("res_cli_pupil.fits")).data)
    assert got["run"]["dump_residuals"] == cli.path("res_py.fits")
    assert got["run"]["pixel_scale_m"] == expected["run"]["pixel_scale_m"]
    # The sheet is written too.
    assert os.path.exists(cli.path("val_py", "summary.json")) and os.path.exists(cli.path("val_py", "sheet.png"))


def test_several_seeds_equal_the_cli_and_a_foreign_cm_is_refused(cli, short, tiny):
    r = cli.run("validate", "tiny_short.yaml", "--cm", "cm_val.h5", "--calibration", "cal", "--seeds", "2",
                "--out", "val_cli2", check=False)
    assert r.returncode in (0, 6), r.stderr
    with open(cli.path("val_cli2", "summary.json")) as f:
        expected = json.load(f)
    got = srtc.validate(short, cli.path("cm_val.h5"), cli.path("cal"), seeds=2, out_dir=cli.path("val_py2"))
    assert got["run"]["n_seeds"] == 2 and len(got["run"]["seeds"]) == 2
    for key in ("passed", "strehl_peak", "max_petal_piston_rms_nm", "tt_jitter_wf_mas"):
        assert got[key] == expected[key], key
    for k in ("atmosphere_seed", "noise_seed", "strehl_peak", "max_petal_piston_rms_nm", "tt_jitter_wf_mas",
              "wavefront_rms_nm", "passed"):
        assert [row[k] for row in got["run"]["seeds"]] == [row[k] for row in expected["run"]["seeds"]], k
    assert got["run"]["spread"] == expected["run"]["spread"]
    assert got["run"]["worst_atmosphere_seed"] == expected["run"]["worst_atmosphere_seed"]
    seeds = [row["atmosphere_seed"] for row in got["run"]["seeds"]]
    assert seeds[1] == seeds[0] + 1
    for row in got["run"]["seeds"]:  # each run's sheet, as the CLI writes it
        assert os.path.exists(os.path.join(row["summary_dir"], "summary.json")), row["summary_dir"]
    # validation.n_seeds of the configuration is the default; a bad count is named.
    d = short.to_dict()
    d["validation"]["n_seeds"] = 2
    again = srtc.validate(srtc.config_from_dict(d), cli.path("cm_val.h5"), cli.path("cal"))
    assert again["run"]["spread"] == got["run"]["spread"] and "summary_dir" not in again["run"]["seeds"][0]
    with pytest.raises(srtc.InvalidArgument, match="seeds"):
        srtc.validate(short, cli.path("cm_val.h5"), cli.path("cal"), seeds=-1)
    with pytest.raises(srtc.ConfigError, match="dump_residuals"):
        srtc.validate(short, cli.path("cm_val.h5"), cli.path("cal"), seeds=2, dump_residuals=cli.path("r2.fits"))
    other = tiny.to_dict()
    other["reconstruction"]["alpha"] = 0.3  # another calibration hash
    with pytest.raises(srtc.Error, match="configuration hash"):
        srtc.validate(srtc.config_from_dict(other), cli.path("cm_val.h5"), cli.path("cal"))
