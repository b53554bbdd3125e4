"""Geometry maps and the IM from Python equal the CLI's files (`srtc geometry --out`, `srtc imat`)."""
import os

import numpy as np
import pytest

import srtc


@pytest.fixture(scope="module")
def cli_geometry(cli):
    cli.run("geometry", "tiny.yaml", "--out", "geo")
    return lambda name: srtc.read_fits_image(cli.path("geo", name + ".fits")).data


def test_maps_equal_the_cli_fits(tiny, cli_geometry):
    g = srtc.geometry(tiny)
    n = 32  # 16 subapertures x 2 pixels
    assert g["pupil"].shape == (n, n)
    # A real pupil: partly transmitting, zero at the corners (outside the ELT).
    assert 0 < g["pupil"].mean() < 1 and g["pupil"][0, 0] == 0
    np.testing.assert_array_equal(g["pupil"], cli_geometry("pupil"))
    np.testing.assert_array_equal(g["pupil_envelope"], cli_geometry("pupil_envelope"))
    np.testing.assert_array_equal(g["petals"], cli_geometry("petals"))
    assert set(np.unique(g["petals"])) == set(range(7))
    assert g["valid_subapertures"].dtype == bool
    np.testing.assert_array_equal(g["valid_subapertures"], cli_geometry("valid_subapertures") > 0.5)
    np.testing.assert_array_equal(g["m4_positions"], cli_geometry("m4_positions"))
    assert g["m4_positions"].shape == (6 * 28, 2) and g["m4_petal"].shape == (6 * 28,)
    # The VDM map of the CLI: 2 valid, 1 rejected, valid indices iy + n_side ix.
    side = g["vdm_n_side"]
    vmap = np.ones((side, side))
    idx = np.asarray(g["vdm_valid_indices"])
    vmap[idx % side, idx // side] = 2.0
    np.testing.assert_array_equal(vmap, cli_geometry("vdm_actuators"))


def test_imat_equals_the_cli_file_bit_for_bit(cli, tiny):
    r = cli.run("--json", "imat", "tiny.yaml", "--out", "im")
    im = srtc.imat(tiny)
    path = cli.path("im", f"imat-{tiny.imat_hash()}.h5")
    assert os.path.exists(path), r.stdout
    f = srtc.read_hdf5(path)["datasets"]
    assert im["v2s"].shape == (im["n_signals"], len(im["kept"]))
    assert np.abs(im["v2s"]).max() > 0
    for name in ("v2s", "column_norms", "reference"):
        np.testing.assert_array_equal(im[name], f[name], err_msg=name)
    for name in ("kept", "valid_subapertures", "vdm_valid_indices"):
        np.testing.assert_array_equal(np.asarray(im[name]), f[name], err_msg=name)
    assert im["imat_hash"] == tiny.imat_hash()


def test_imat_method_is_checked(tiny):
    with pytest.raises(srtc.InvalidArgument) as e:
        srtc.imat(tiny, method="fastest")
    assert "fast or brute" in str(e.value)
