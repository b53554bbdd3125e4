"""srtc: command matrices for the METIS SCAO system, from Python.

A thin layer over the C++ library (the compiled module srtc._srtc): every function calls the
library functions of the CLI subcommand it names, so a result equals the CLI's file for the same
inputs. No physics is computed in Python. Errors are srtc.Error and its subclasses
(InvalidArgument, DimensionMismatch, NumericalError, IoError, ConfigError) with the library's
messages.

    import srtc
    config = srtc.load_config("examples/metis-lite.yaml")
    updater = srtc.CmUpdater(config, "matrices/metis-lite-<hash>/calibration")
    s2m = updater.update(23.4)      # float32 view, overwritten by the next update
    updater.write("cm23.4.fits")    # as `srtc cm --rotation-deg 23.4 --out cm23.4.fits`
"""
import json as _json

from ._srtc import (  # noqa: F401  (the public API)
    __version__,
    Error,
    InvalidArgument,
    DimensionMismatch,
    NumericalError,
    IoError,
    ConfigError,
    Config,
    Misregistration,
    CommandMatrix,
    CmUpdater,
    calibrate,
    Calibration,
    FitsImage,
    load_config,
    parse_config,
    config_reference,
    config_template,
    geometry,
    imat,
    read_calibration,
    write_calibration,
    read_cm,
    read_cm_contents,
    write_cm,
    read_table_entry,
    write_table_entry,
    table_entry_path,
    float32_data_hash,
    read_fits_image,
    read_fits_extension,
    write_fits_image,
    read_fits_cube,
    write_fits_cube,
    write_fits_table,
    list_fits_hdus,
    read_hdf5,
    write_hdf5,
    read_m4_positions,
    read_m4_stiffness,
    read_m4_influence,
    make_provenance,
    read_text_file,
    write_text_file,
)
from . import _srtc


def config_from_dict(d, base_dir=""):
    """A configuration from a dict of sections (as Config.to_dict gives): validated as a file is."""
    return parse_config(_json.dumps(d), base_dir, "<dict>")


def config_to_dict(config):
    """The fully resolved configuration as a dict (every default)."""
    return _json.loads(config.to_json())


Config.to_dict = config_to_dict


def analyze(cube, pupil, pixel_scale_m, unit="nm", wavelength_m=3.7e-6, psf_size=512, loop_hz=1000.0,
            n_zernike=21):
    """AOSAT metrics of residual wavefronts, as `srtc analyze --json-out` reports them.

    cube: (n_frames, n, n) residual OPD (or phase, unit "rad") maps, map[iy, ix]; pupil: (n, n)
    transmission. Returns the report as a dict (the CLI's JSON document, key for key)."""
    return _json.loads(_srtc._analyze_json(cube, pupil, pixel_scale_m, unit, wavelength_m, psf_size, loop_hz,
                                           n_zernike))


def validate(config, cm_path, calibration_dir="", rotation_deg=None, out_dir="", force_foreign=False, seeds=0,
             dump_residuals=""):
    """A closed-loop validation, as `srtc validate CONFIG --cm cm_path [--calibration DIR]
    [--rotation-deg R] [--seeds N] [--out out_dir]`. seeds: 0 = validation.n_seeds of the
    configuration; run k uses atmosphere.seed + k and validation.noise_seed + k. Returns the
    summary.json document as a dict (verdict, KPPs, thresholds, the time series under
    "time_series" as arrays); with several seeds it is the worst run's (lowest Strehl) with the
    verdict over all runs, and run["seeds"] (one row per run) and run["spread"] (min / max / mean
    / std) hold every run's figures. out_dir, when given, receives the whole sheet (with several
    seeds also each run's, in out_dir/seed_<atmosphere>_<noise>/). dump_residuals (one seed): the
    science residual cube [nm] and its pupil, as `srtc validate --dump-residuals`."""
    summary = _json.loads(_srtc._validate_json(config, cm_path, calibration_dir, rotation_deg, out_dir, force_foreign,
                                               int(seeds), str(dump_residuals)))
    import numpy as _np
    ts = summary.get("time_series", {})
    for k, v in list(ts.items()):
        ts[k] = _np.asarray(v, dtype=float)
    return summary
