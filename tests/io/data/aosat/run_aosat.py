#!/usr/bin/python3
"""Runs AOSAT (mfeldt/AOSAT, by hand, outside srtc) on the cubes that
tests/io/aosat_json_test.cpp writes, and prints AOSAT's numbers as JSON
(tests/io/data/aosat/aosat_reference.json). srtc does not ship or copy AOSAT:
this script only imports it. Usage (README.md beside this file):

  PYTHONPATH=POPPY_SRC:AOSAT_SRC/src /usr/bin/python3 run_aosat.py CUBE_DIR > aosat_reference.json

CUBE_DIR holds pupil.fits and one folder per cube (cube_1.fits, OPD in nm).
The correlation-time pixels: AOSAT draws them with the unseeded np.random;
here np.random.random is replaced by (arange(n) + 0.5) / n, the pixels srtc
takes. The TVC vectors are given twice: AOSAT's own (numpy's default argsort)
as *_aosat_sort, and the same maps of AOSAT binned with a stable argsort (what
srtc reports). FRG: per fragment over time from AOSAT's own per-frame arrays
(pistont, ttxt, ttyt), not master's frame-indexed ttx/tty.
"""
import json
import os
import sys

import numpy as np
import pandas as pd

import aosat
from aosat import analyze, aosat_cfg
from aosat.analyzers_.frg_analyzer import frg_analyzer
from aosat.analyzers_.phs_analyzer import phs_analyzer
from aosat.analyzers_.psf_analyzer import psf_analyzer
from aosat.analyzers_.tvc_analyzer import tvc_analyzer
from aosat.analyzers_.zrn_analyzer import zrn_analyzer

PIXEL_M = 0.3
CUBES = ["ao", "petal", "tt", "z6"]
LAMBDAS = {"1um": 1.0e-6, "3.7um": 3.7e-6}


def radial(tvc, sd, kind):
    """numpy.interp(arange(50) aspp, rvec, rolling(50) stats) with the given argsort kind."""
    sdim = sd["sdim"]
    x, y = np.mgrid[-sdim / 2:sdim / 2, -sdim / 2:sdim / 2]
    r = np.sqrt(x ** 2 + y ** 2).ravel()
    order = np.argsort(r, kind=kind)
    rvec = r[order] * sd["aspp"]
    sep = np.arange(50) * sd["aspp"]
    out = {"sepvec_arcsec": sep.tolist()}
    for name, m in (("tvc", tvc.contrast), ("raw", tvc.rcontrast)):
        s = pd.Series(np.asarray(m).ravel()[order])
        for stat in ("mean", "min", "max"):
            v = getattr(s.rolling(window=50), stat)().to_numpy()
            out["%s_ctrst%s" % (name, stat)] = [None if not np.isfinite(q) else float(q) for q in np.interp(sep, rvec, v)]
    return out


def run(cube_dir, name, lam):
    setup = os.path.join(cube_dir, "%s_%s.setup" % (name, lam))
    with open(setup, "w") as f:
        f.write("pupilmask = 'pupil.fits'\nscreen_dir = '%s'\nscreen_fpattern = 'cube_*.fits'\n" % name)
        f.write("phaseunit = 'nm'\nan_lambda = %r\nppm = %r\nembed_frame = [512, 512]\n" % (LAMBDAS[lam], 1.0 / PIXEL_M))
        f.write("loopfreq = 1000.0\nzterms = 20\nskipstep = 1\nstartskip = 0\ntotalnumber = %d\n" % 50)
        f.write("aosat_fft_forcenumpy = True\naosat_logfile = None\naosat_loglevel = 'ERROR'\n")
    aosat_cfg.CFG_SETTINGS = aosat_cfg.configure(setup)
    aosat_cfg.configureLogging(aosat_cfg.CFG_SETTINGS)
    sd = analyze.setup()
    psf, frg, phs, zrn = psf_analyzer(sd), frg_analyzer(sd), phs_analyzer(sd), zrn_analyzer(sd)
    icor, nocor = tvc_analyzer(sd, ctype="icor"), tvc_analyzer(sd, ctype="nocor")
    real_random = np.random.random
    np.random.random = lambda n: (np.arange(n) + 0.5) / n
    try:
        analyze.run([psf, frg, icor, nocor, phs, zrn])
    finally:
        np.random.random = real_random
    lam_m = LAMBDAS[lam]
    nm = lam_m / 2 / np.pi * 1e9
    mas = lam_m / 2 / np.pi / np.pi * 180 * 3600 * 1000
    res = {
        "n_frames": int(len(psf.sr_wf)), "sdim": int(sd["sdim"]), "pupildiam_px": int(sd["pupildiam"]),
        "aspp_arcsec": float(sd["aspp"]),
        "s_psf": float(psf.strehl), "s_wf": float(psf.sr_wf.mean()),
        "ttjit_psf_mas": float(psf.ttjit_psf), "ttq90_psf_mas": float(psf.ttq90_psf),
        "ttjit_wf_mas": float(psf.ttjit), "ttq90_wf_mas": float(psf.ttq90), "std_wf_nm": float(phs.rms),
        "frg": {
            "pist_mean_nm": (frg.pistont.mean(axis=0) * nm).tolist(), "pist_std_nm": (frg.pistont.std(axis=0) * nm).tolist(),
            "ttx_mean_mas": (frg.ttxt.mean(axis=0) * mas).tolist(), "ttx_std_mas": (frg.ttxt.std(axis=0) * mas).tolist(),
            "tty_mean_mas": (frg.ttyt.mean(axis=0) * mas).tolist(), "tty_std_mas": (frg.ttyt.std(axis=0) * mas).tolist(),
        },
        "zrn": {"modes_mean_nm": zrn.modes.tolist(), "modes_std_nm": zrn.dmodes.tolist()},
    }
    for tvc in (nocor, icor):
        block = radial(tvc, sd, "stable")
        block["estim_corr_time_ms"] = 1000.0 * tvc.corrlen / sd["loopfreq"]
        own = radial(tvc, sd, "quicksort")
        for k, v in own.items():
            if k != "sepvec_arcsec":
                block[k + "_aosat_sort"] = v
        res["tvc_" + tvc.ctype] = block
    return res


def main():
    cube_dir = os.path.abspath(sys.argv[1])
    out = {"aosat_commit": "23b8835", "pixel_m": PIXEL_M, "runs": {}}
    for name in CUBES:
        for lam in LAMBDAS:
            out["runs"]["%s_%s" % (name, lam)] = run(cube_dir, name, lam)
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
