#!/usr/bin/env python3
"""A CM for one pupil angle from Python: loads a configuration and its calibration (`srtc calibrate`),
computes the CM for the angle and mis-registration asked for, prints what it is and, with --out,
writes it as `srtc cm --rotation-deg ANGLE --out FILE` would (.fits + _m2c.fits, or .h5).

    PYTHONPATH=build/python python3 examples/python/cm_for_angle.py \\
        examples/metis-lite.yaml matrices/metis-lite-<hash>/calibration 23.4 --out out/cm23.4.fits
"""
import argparse
import sys

import numpy as np

import srtc


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config", help="configuration (YAML) the calibration was made from")
    p.add_argument("calibration", help="calibration folder of `srtc calibrate`")
    p.add_argument("rotation_deg", type=float, help="pupil angle of the CM [deg]")
    p.add_argument("--shift-x-m", type=float, default=None, help="M4 shift along x [m] (default: the configuration's)")
    p.add_argument("--shift-y-m", type=float, default=None, help="M4 shift along y [m] (default: the configuration's)")
    p.add_argument("--zonal", action="store_true", help="the zonal CM s2c = m2c s2m instead of s2m")
    p.add_argument("--out", help="write the CM to this .fits or .h5 file")
    a = p.parse_args()
    try:
        config = srtc.load_config(a.config)
        updater = srtc.CmUpdater(config, a.calibration)
        misreg = config.misregistration()
        if a.shift_x_m is not None:
            misreg.shift_x_m = a.shift_x_m
        if a.shift_y_m is not None:
            misreg.shift_y_m = a.shift_y_m
        cm = updater.update(a.rotation_deg, misreg, kind="zonal" if a.zonal else "modal")
        # cm is a view of the updater's buffer: the next update overwrites it (np.array(cm) keeps a copy).
        t = updater.timing
        print(f"{'s2c' if a.zonal else 's2m'} {cm.shape[0]} x {cm.shape[1]} float32 at {a.rotation_deg} deg "
              f"({updater.calibration_pupil} calibration) in {t['total_s']:.3f} s; "
              f"rms {np.sqrt(np.mean(np.square(cm, dtype=np.float64))):.4g}")
        if a.out:
            updater.write(a.out)
            print(f"wrote {a.out}")
    except srtc.Error as e:
        sys.exit(f"cm_for_angle: error: {e}")


if __name__ == "__main__":
    main()
