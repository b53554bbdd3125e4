"""CmUpdater: CMs equal to `srtc cm`'s for the same angle, returned without copying."""
import gc
import os

import numpy as np
import pytest

import srtc


@pytest.fixture(scope="module")
def updater(tiny, calibration):
    return srtc.CmUpdater(tiny, calibration)


def test_update_equals_the_cli_cm(cli, calibration, updater):
    cli.run("cm", "tiny.yaml", "--calibration", "cal", "--rotation-deg", "12.5", "--out", "cm12.5.fits")
    s2m = updater.update(12.5)
    expected = srtc.read_fits_image(cli.path("cm12.5.fits"))
    assert expected.bitpix == -32 and s2m.dtype == np.float32
    np.testing.assert_array_equal(s2m, expected.data.astype(np.float32))
    cm = updater.command_matrix
    assert cm.rotation_deg == 12.5 and cm.kind == "modal" and cm.n_modes == s2m.shape[0]


def test_misregistration_and_zonal_equal_the_cli(cli, updater):
    cli.run("cm", "tiny.yaml", "--calibration", "cal", "--rotation-deg", "7", "--shift-x-m", "0.3",
            "--rotation-misreg-deg", "0.5", "--zonal", "--out", "cm7z.h5")
    s2c = updater.update(7.0, {"shift_x_m": 0.3, "rotation_deg": 0.5}, kind="zonal")
    expected = srtc.read_cm(cli.path("cm7z.h5"))
    assert expected.kind == "zonal" and s2c.shape == expected.data.shape
    np.testing.assert_array_equal(s2c, expected.data)
    # The same mis-registration as an object.
    again = updater.update(7.0, srtc.Misregistration(shift_x_m=0.3, rotation_deg=0.5), kind="zonal")
    np.testing.assert_array_equal(again, expected.data)


def test_update_is_a_view_overwritten_by_the_next_update(updater):
    a = updater.update(3.0)
    first = a.copy()
    assert not a.flags.owndata and a.base is not None
    assert not a.flags.writeable
    address = a.__array_interface__["data"][0]
    b = updater.update(21.0)
    assert b.__array_interface__["data"][0] == address  # the same buffer
    np.testing.assert_array_equal(a, b)                  # a was overwritten in place
    assert not np.array_equal(a, first)                  # by another angle's CM
    # Modal and zonal CMs have their own buffers.
    z = updater.update(3.0, kind="zonal")
    assert z.__array_interface__["data"][0] != address
    np.testing.assert_array_equal(a, b)


def test_the_view_outlives_its_updater(tiny, calibration):
    u = srtc.CmUpdater(tiny, calibration)
    a = u.update(5.0)
    expected = a.copy()
    del u
    gc.collect()
    np.testing.assert_array_equal(a, expected)  # the base keeps the buffer alive


def test_write_equals_the_cli_file(cli, updater):
    cli.run("cm", "tiny.yaml", "--calibration", "cal", "--rotation-deg", "12.5", "--out", "cli12.5.h5")
    updater.update(12.5)
    out = cli.path("py", "py12.5.h5")
    updater.write(out)
    a, b = srtc.read_cm(out), srtc.read_cm(cli.path("cli12.5.h5"))
    np.testing.assert_array_equal(a.data, b.data)
    for field in ("kind", "rotation_deg", "alpha", "alpha_f", "n_modes", "fitting_mode", "calibration_pupil",
                  "config_hash"):
        assert getattr(a, field) == getattr(b, field), field
    ca, cb = srtc.read_cm_contents(out, a), srtc.read_cm_contents(cli.path("cli12.5.h5"), b)
    np.testing.assert_array_equal(ca["valid_subapertures"], cb["valid_subapertures"])
    np.testing.assert_array_equal(ca["reference"], cb["reference"])
    pa = srtc.read_hdf5(out)["provenance"]
    pb = srtc.read_hdf5(cli.path("cli12.5.h5"))["provenance"]
    assert pa["config_hash"] == pb["config_hash"] and pa["options"] == pb["options"]


def test_a_calibration_of_another_configuration_is_refused(cli, calibration):
    other = srtc.parse_config(open(cli.path("tiny.yaml")).read().replace("alpha: 0.1", "alpha: 0.3"), cli.work)
    with pytest.raises(srtc.ConfigError) as e:
        srtc.CmUpdater(other, calibration)
    assert "configuration" in str(e.value)
    srtc.CmUpdater(other, calibration, force_foreign=True).update(0.0)


def test_bad_arguments_raise_with_the_library_message(updater, cli):
    with pytest.raises(srtc.InvalidArgument):
        updater.update(1.0, kind="diagonal")
    with pytest.raises(srtc.Error) as e:
        updater.update(1.0, {"magnification_x": -1.0})
    assert "magnification_x" in str(e.value)
    with pytest.raises(srtc.IoError) as e:
        srtc.CmUpdater(srtc.load_config(cli.path("tiny.yaml")), cli.path("no_calibration"))
    assert "no_calibration" in str(e.value)
    assert os.path.exists(cli.path("cal", "calibration.h5"))


def test_an_angle_table_calibration_equals_the_cli(cli, tiny):
    cli.run("calibrate", "tiny.yaml", "--angle-table", "0:30:10", "--out", "table")
    u = srtc.CmUpdater(tiny, cli.path("table"))
    assert u.calibration_pupil == "table"
    for angle, nearest in ((14.0, False), (14.0, True)):
        out = "t14.fits"
        cli.run("cm", "tiny.yaml", "--calibration", "table", "--rotation-deg", str(angle), "--out", out,
                *(["--nearest-first"] if nearest else []))
        s2m = u.update(angle, nearest_only=nearest)
        name = "t14_nearest.fits" if nearest else out
        np.testing.assert_array_equal(s2m, srtc.read_fits_image(cli.path(name)).data.astype(np.float32))
        cm = u.command_matrix
        # Interpolated between the entries at 10 and 20 deg (weight 0.4), or the nearest entry alone.
        assert (cm.table_lo_deg, cm.table_hi_deg) == ((10.0, 10.0) if nearest else (10.0, 20.0)) and cm.table_hash
        assert cm.table_weight == pytest.approx(0.0 if nearest else 0.4)
        # The reference signals of the file are the table's at this angle.
        ref = srtc.read_cm_contents(cli.path(name), srtc.read_cm(cli.path(name)))["reference"]
        np.testing.assert_array_equal(u.file_contents["reference"], ref)


def test_the_petal_correction_equals_the_cli(cli):
    with open(cli.path("petal.yaml"), "w") as f:
        f.write(open(cli.path("tiny.yaml")).read() + "fitting:\n  petal_correction: piston\n")
    cli.run("calibrate", "petal.yaml", "--out", "cal_petal")
    cli.run("cm", "petal.yaml", "--calibration", "cal_petal", "--rotation-deg", "17", "--out", "p17.fits")
    u = srtc.CmUpdater(srtc.load_config(cli.path("petal.yaml")), cli.path("cal_petal"))
    assert u.petal_correction
    np.testing.assert_array_equal(u.update(17.0), srtc.read_fits_image(cli.path("p17.fits")).data.astype(np.float32))
    assert u.timing["petal_s"] > 0
