"""analyze on a numpy cube equals `srtc analyze` on the same cube in a FITS file."""
import json

import numpy as np
import pytest

import srtc


@pytest.fixture(scope="module")
def cube_and_pupil(cli, tiny):
    pupil = srtc.geometry(tiny)["pupil"]
    rng = np.random.default_rng(11)
    # Residuals [nm]: a random static part and a random per-frame part, on the pupil.
    cube = (rng.normal(0, 40, size=(1, 32, 32)) + rng.normal(0, 20, size=(6, 32, 32))) * (pupil > 0)
    srtc.write_fits_cube(cli.path("cube.fits"), cube)
    srtc.write_fits_image(cli.path("pupil_a.fits"), pupil)
    return cube, pupil


def test_analyze_equals_the_cli_report(cli, cube_and_pupil):
    cube, pupil = cube_and_pupil
    pixel = 40.0 / 32
    cli.run("analyze", "--phase", "cube.fits", "--pupil", "pupil_a.fits", "--pixel-scale-m", str(pixel),
            "--psf-size", "64", "--n-zernike", "15", "--json-out", "analyze.json")
    with open(cli.path("analyze.json")) as f:
        expected = json.load(f)
    got = srtc.analyze(cube, pupil, pixel, psf_size=64, n_zernike=15)
    assert got == expected  # every key and number (JSON doubles read back exactly)
    assert got["n_frames"] == 6 and 0 < got["strehl_peak"] < 1 and "aosat" in got


def test_analyze_units_and_errors(cube_and_pupil):
    cube, pupil = cube_and_pupil
    pixel = 40.0 / 32
    nm = srtc.analyze(cube, pupil, pixel, psf_size=64)
    um = srtc.analyze(cube * 1e-3, pupil, pixel, unit="um", psf_size=64)
    assert um["wavefront_rms_nm"] == pytest.approx(nm["wavefront_rms_nm"], rel=1e-9)
    with pytest.raises(srtc.InvalidArgument) as e:
        srtc.analyze(cube, pupil, pixel, n_zernike=100000)
    assert "--n-zernike" in str(e.value)
    with pytest.raises(srtc.DimensionMismatch):
        srtc.analyze(cube[:, :16, :16], pupil, pixel)
    with pytest.raises(srtc.InvalidArgument):
        srtc.analyze(cube, pupil, pixel, unit="furlong")
