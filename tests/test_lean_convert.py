"""`insgnss convert` of text inputs never loads numba (with LLVM about 60 MB of the command's
memory, #27): only the base-station position check needs it, and only when one is given."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from insgnss_cli.simulate.kf_gins_writer import write_kf_gins_gnss, write_kf_gins_imu

WEEK = 2300


def test_convert_of_text_loads_no_numba(tmp_path):
    t = WEEK * 604800.0 + 100.0 + np.arange(2000) * 0.005
    write_kf_gins_imu(tmp_path / "imu.txt", t, np.full((len(t), 3), 1e-5), np.tile([0.0, 0.0, 0.049], (len(t), 1)))
    tg = t[::200]
    write_kf_gins_gnss(tmp_path / "gnss.txt", tg, np.full(len(tg), 0.53), np.full(len(tg), 1.99),
                       np.full(len(tg), 20.0), np.full((len(tg), 3), 0.5))
    code = f"""
import sys
from pathlib import Path
from insgnss_cli.convert import Sources, convert
p = Path({str(tmp_path)!r})
res = convert(Sources(imu_text=p / "imu.txt", imu_format="kf-gins", gnss_text=p / "gnss.txt", gnss_format="kf-gins",
                      gps_week={WEEK}), p / "trial.h5")
print(len(res.groups["imu"]), "numba" in sys.modules)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["2000", "False"]
