"""Every srtc file type written and read back from Python (and read as the CLI wrote it)."""
import os

import numpy as np
import pytest

import srtc


def test_fits_image_round_trip_keeps_type_and_header(tmp_path):
    rng = np.random.default_rng(3)
    m64 = rng.normal(size=(5, 7))
    m32 = m64.astype(np.float32)
    header = {"OBSERVER": "srtc", "EXPTIME": 1.5, "NFRAMES": 12, "FLAG": True}
    srtc.write_fits_image(str(tmp_path / "a.fits"), m64, header)
    srtc.write_fits_image(str(tmp_path / "b.fits"), m32)
    a, b = srtc.read_fits_image(str(tmp_path / "a.fits")), srtc.read_fits_image(str(tmp_path / "b.fits"))
    assert a.bitpix == -64 and b.bitpix == -32
    np.testing.assert_array_equal(a.data, m64)
    np.testing.assert_array_equal(b.data, m32.astype(np.float64))
    for k, v in header.items():
        assert a.header[k] == v, k


def test_fits_cube_and_table(tmp_path):
    cube = np.arange(2 * 3 * 4, dtype=np.float64).reshape(2, 3, 4)
    srtc.write_fits_cube(str(tmp_path / "c.fits"), cube, {"BUNIT": "nm"})
    back, header = srtc.read_fits_cube(str(tmp_path / "c.fits"))
    np.testing.assert_array_equal(back, cube)
    assert header["BUNIT"] == "nm"
    hdus = srtc.list_fits_hdus(str(tmp_path / "c.fits"))
    assert hdus[0]["naxes"] == [4, 3, 2]  # FITS order: NAXIS1 = x
    srtc.write_fits_table(str(tmp_path / "t.fits"), "SERIES", [("time", "s", np.arange(4.0))])
    hdus = srtc.list_fits_hdus(str(tmp_path / "t.fits"))
    assert [h["extname"] for h in hdus][1] == "SERIES" and hdus[1]["type"] == "binary_table"


def test_hdf5_round_trip_of_every_dataset_type(tmp_path):
    path = str(tmp_path / "d.h5")
    dense = np.arange(6.0).reshape(2, 3)
    sparse = {"shape": (3, 2), "data": np.array([1.0, 2.0, 3.0]), "indices": np.array([0, 2, 1], dtype=np.int32),
              "indptr": np.array([0, 2, 3], dtype=np.int32)}
    srtc.write_hdf5(path, {"dense": dense, "single": dense.astype(np.float32), "vector": np.array([1.0, 2.0]),
                           "index": np.array([3, 1, 4], dtype=np.int32), "sparse": sparse},
                    {"": {"note": "hello", "count": 3, "scale": 0.5}, "dense": {"units": "m"}},
                    provenance=srtc.make_provenance("0123456789abcdef", {"alpha": "0.1"}))
    f = srtc.read_hdf5(path)
    d = f["datasets"]
    np.testing.assert_array_equal(d["dense"], dense)
    assert d["single"].dtype == np.float32
    np.testing.assert_array_equal(d["vector"], [1.0, 2.0])
    np.testing.assert_array_equal(d["index"], [3, 1, 4])
    for k in ("data", "indices", "indptr"):
        np.testing.assert_array_equal(d["sparse"][k], sparse[k])
    assert tuple(d["sparse"]["shape"]) == (3, 2)
    root = dict(f["attributes"][""])
    assert root["note"] == "hello" and root["count"] == "3"
    assert dict(f["attributes"]["dense"])["units"] == "m"
    assert f["provenance"]["config_hash"] == "0123456789abcdef" and f["provenance"]["options"] == {"alpha": "0.1"}


def test_calibration_round_trip(calibration, tmp_path):
    cal, extras, prov = srtc.read_calibration(calibration)
    assert cal.calibration_pupil == "envelope" and cal.s2v.shape[0] == len(extras["vdm_kept"])
    out = str(tmp_path / "cal2")
    srtc.write_calibration(out, cal, prov, extras)
    back, extras2, prov2 = srtc.read_calibration(out)
    for name in ("s2v", "m2c", "lambda_", "q", "penalty"):
        np.testing.assert_array_equal(getattr(back, name), getattr(cal, name), err_msg=name)
    for k in ("data", "indices", "indptr"):
        np.testing.assert_array_equal(back.v2p[k], cal.v2p[k])
    for name in ("alpha", "alpha_f", "scale_s", "pupil_grid_n", "pupil_grid_pixel_m", "config_hash"):
        assert getattr(back, name) == getattr(cal, name), name
    for name in ("v2s", "valid_subapertures", "reference"):
        np.testing.assert_array_equal(extras2[name], extras[name], err_msg=name)
    assert prov2["config_hash"] == prov["config_hash"]


def test_cm_round_trip_fits_and_hdf5(tiny, calibration, tmp_path):
    u = srtc.CmUpdater(tiny, calibration)
    u.update(4.0)
    cm = u.command_matrix
    contents = u.file_contents
    for name in ("cm.fits", "cm.h5"):
        path = str(tmp_path / name)
        srtc.write_cm(path, cm, u.m2c, srtc.make_provenance(tiny.hash()), contents)
        back = srtc.read_cm(path)
        np.testing.assert_array_equal(back.data, cm.data)
        assert back.rotation_deg == 4.0 and back.config_hash == cm.config_hash
        c = srtc.read_cm_contents(path, back)
        np.testing.assert_array_equal(c["reference"], contents["reference"])
    # The FITS m2c beside the CM and its hash.
    m2c = srtc.read_fits_image(str(tmp_path / "cm_m2c.fits"))
    assert srtc.read_fits_image(str(tmp_path / "cm.fits")).header["M2CHASH"] == \
        srtc.float32_data_hash(m2c.data.astype(np.float32))


def test_table_entry_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    entry = {"angle_deg": 2.5, "v2s": rng.normal(size=(8, 3)).astype(np.float32),
             "noise_variance": rng.uniform(size=8), "reference": rng.normal(size=8)}
    d = str(tmp_path / "tab")
    srtc.write_table_entry(d, entry, "feedfacecafebeef", srtc.make_provenance("0123456789abcdef"))
    assert os.path.exists(srtc.table_entry_path(d, 2.5))
    back = srtc.read_table_entry(d, 2.5, "feedfacecafebeef")
    for k in ("v2s", "noise_variance", "reference"):
        np.testing.assert_array_equal(back[k], entry[k])
    with pytest.raises(srtc.IoError):
        srtc.read_table_entry(d, 2.5, "another-table")


def test_a_missing_file_names_itself(tmp_path):
    for read in (srtc.read_fits_image, srtc.read_hdf5, srtc.read_cm):
        with pytest.raises(srtc.IoError) as e:
            read(str(tmp_path / "missing.file"))
        assert "missing.file" in str(e.value)


def test_text_files(tmp_path, tiny):
    p = str(tmp_path / "c.yaml")
    srtc.write_text_file(p, tiny.to_yaml())
    assert srtc.load_config(p).hash() == tiny.hash()
    assert srtc.read_text_file(p) == tiny.to_yaml()
