"""Decoders: NovAtel OEM logs (novatel.py), ADIS16488 raw frames (adis.py), public text formats (text.py)."""

# What gives a trial raw observations (/gnss/obs) and broadcast ephemerides: named in the messages
# of the commands that need them (TC, SPP).
RAW_OBSERVATION_INPUTS = "NovAtel RANGE/RANGECMP, u-blox RXM-RAWX, RINEX observation files, RTCM 3 MSM"
EPHEMERIS_INPUTS = "NovAtel GPSEPHEM/RAWEPHEM, u-blox RXM-SFRBX, RINEX navigation files"
