#!/usr/bin/env python3
"""A CM file read by someone else's code (issue 10): opens the CM FITS alone and the CM HDF5 alone
with astropy / h5py, builds the slope vector of a simulated detector frame with only the file's
mask, order and reference (the README's reader), and checks that the modal command equals srtc's
own path (`srtc apply-cm`: the closed loop's PWFS signals times the CM).

Usage: cm_reader_test.py SRTC_BINARY WORK_DIR. Exit code 77 (CTest: skipped) without numpy,
h5py or astropy (Debian: python3-h5py, python3-astropy)."""
import os
import shutil
import subprocess
import sys

try:
    import numpy as np
    import h5py
    from astropy.io import fits
except ImportError as e:  # not installed: skipped, not passed
    print(f"SKIP: {e} (install python3-h5py and python3-astropy)")
    sys.exit(77)

SRTC, WORK = sys.argv[1], sys.argv[2]
TINY = ("name: tiny\nwfs:\n  n_subapertures: 16\nm4:\n  pitch_m: 2.8125\n  actuators_per_petal: 28\n"
        "reconstruction:\n  alpha: 0.1\n")


def srtc(*args):
    r = subprocess.run([SRTC, *args], cwd=WORK, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"srtc {' '.join(args)} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")


def slopes(frame, mask, ref, natural_order=False):
    """The README's reader: column-major numbering, DETLAYOU, mean-flux normaliser, Sx then Sy.
    natural_order=True numbers the subapertures as np.flatnonzero(mask) (the trap)."""
    n = mask.shape[0]
    iy, ix = np.nonzero(mask) if natural_order else np.nonzero(mask.T)[::-1]
    i1, i2 = frame[n + iy, n + ix], frame[n + iy, ix]
    i3, i4 = frame[iy, ix], frame[iy, n + ix]
    norm = (i1 + i2 + i3 + i4).sum() / mask.sum()
    return np.concatenate([i1 - i2 + i4 - i3, i1 + i2 - i3 - i4]) / norm - ref


def main():
    shutil.rmtree(WORK, ignore_errors=True)
    os.makedirs(WORK)
    with open(os.path.join(WORK, "tiny.yaml"), "w") as f:
        f.write(TINY)
    srtc("calibrate", "tiny.yaml", "--out", "cal")
    for out in ("cm.fits", "cm.h5"):
        srtc("cm", "tiny.yaml", "--calibration", "cal", "--rotation-deg", "12.5", "--out", out)
    # A simulated frame: tilt plus an astigmatism-like term, 32 x 32 pupil pixels (16 x 2), NAXIS1 = x.
    n_pix = 32
    y, x = np.mgrid[0:n_pix, 0:n_pix] / (n_pix - 1) - 0.5
    fits.writeto(os.path.join(WORK, "opd.fits"), 40e-9 * x - 25e-9 * y + 30e-9 * (x * x - y * y), overwrite=True)
    srtc("wfs", "tiny.yaml", "--phase", "opd.fits", "--noise-free", "--out", "wfs")
    srtc("apply-cm", "tiny.yaml", "--calibration", "cal", "--cm", "cm.fits", "--frame", "wfs/wfs_image.fits",
         "--out", "command.fits")
    frame = fits.getdata(os.path.join(WORK, "wfs/wfs_image.fits")).astype(np.float64)
    expected = fits.getdata(os.path.join(WORK, "command.fits"))[0]
    failures = []

    with fits.open(os.path.join(WORK, "cm.fits")) as h:  # the FITS CM alone
        hdr = h[0].header
        s2m, mask, ref = h[0].data.astype(np.float64), h["VALIDSUB"].data > 0.5, h["REFSIG"].data[0]
        if not (mask.sum() == hdr["NSUBAP"] and hdr["NSLOPES"] == 2 * hdr["NSUBAP"] == s2m.shape[1]):
            failures.append(f"FITS counts: mask {mask.sum()}, NSUBAP {hdr['NSUBAP']}, NSLOPES {hdr['NSLOPES']}")
        if hdr["BUNIT"] != "m" or "flatnonzero(mask.T)" not in hdr["SUBAPNUM"]:
            failures.append(f"FITS BUNIT {hdr['BUNIT']!r} / SUBAPNUM {hdr['SUBAPNUM']!r}")
        got = s2m @ slopes(frame, mask, ref)
        err = np.linalg.norm(got - expected) / np.linalg.norm(expected)
        print(f"FITS: {s2m.shape[0]} modes, relative difference to srtc {err:.2e}")
        if not err < 1e-9:
            failures.append(f"FITS command differs from srtc's by {err:.2e}")
        # the m2c it names, with the hash of its data
        m2c = fits.getdata(os.path.join(WORK, hdr["M2CFILE"]))
        hsh = 0xcbf29ce484222325
        for b in np.ascontiguousarray(m2c, ">f4").tobytes():
            hsh = ((hsh ^ b) * 0x100000001b3) % 2**64
        if f"{hsh:016x}" != hdr["M2CHASH"]:
            failures.append(f"M2CHASH {hdr['M2CHASH']} != hash of {hdr['M2CFILE']} {hsh:016x}")

    with h5py.File(os.path.join(WORK, "cm.h5"), "r") as f:  # the HDF5 CM alone
        s2m = f["s2m"][...].astype(np.float64)
        mask, ref = f["valid_subapertures"][...] > 0.5, f["reference_signals"][...]
        if not (mask.sum() == f.attrs["n_subapertures"] and 2 * mask.sum() == f.attrs["n_signals"] == s2m.shape[1]):
            failures.append("HDF5 counts")
        if f["s2m"].attrs["units"] != "m" or f["m2c"].attrs["units"] != "m/m":
            failures.append("HDF5 units")
        got = s2m @ slopes(frame, mask, ref)
        err = np.linalg.norm(got - expected) / np.linalg.norm(expected)
        print(f"HDF5: relative difference to srtc {err:.2e}")
        if not err < 1e-9:
            failures.append(f"HDF5 command differs from srtc's by {err:.2e}")
        # the natural numpy order is the trap: it must give another command (else this test
        # could not tell the orders apart)
        wrong = s2m @ slopes(frame, mask, ref, natural_order=True)
        if not np.linalg.norm(wrong - expected) > 1e-3 * np.linalg.norm(expected):
            failures.append("np.flatnonzero(mask) order gives the same command: the order check cannot fail")

    if not np.linalg.norm(expected) > 0:
        failures.append("srtc's command is zero: the frame senses nothing")
    for f in failures:
        print("FAIL:", f)
    shutil.rmtree(WORK, ignore_errors=True)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
