"""What a simulation produces (:func:`run.simulate`): the truth, the IMU increments and errors, the
broadcast ephemerides, the receiver's (and a base station's) observations and the SPP of them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from insgnss_cli.simulate import gnss as sim_gnss
from insgnss_cli.simulate import imu as sim_imu
from insgnss_cli.simulate.trajectory import Truth


@dataclass
class Simulation:
    truth: Truth
    dtheta_b: np.ndarray
    dvel_b: np.ndarray
    imu_errors: sim_imu.ImuErrors
    eph: dict[str, np.ndarray]  # the broadcast sets (logged, in trial.h5, used by the SPP)
    gnss: sim_gnss.SimulatedGnss
    spp: dict[str, np.ndarray]
    alpha: np.ndarray
    beta: np.ndarray
    glonass_eph: dict[str, np.ndarray] | None = None  # gnss/glonass_ephemeris columns (GLONASS simulated)
    base: BaseStation | None = None
    eph_reference: dict[str, np.ndarray] | None = None  # the rows defining the simulated Keplerian orbits


@dataclass
class BaseStation:
    """The simulated base station: its antenna position (ECEF m, the truth and the 'given' one) and data."""

    r_e: np.ndarray
    gnss: sim_gnss.SimulatedGnss
