"""pathcorr: offline path correction for industrial robot cells with a laser stripe sensor.

SI units inside (metres, radians, seconds); mm and degrees only at the edges (cell files,
protocol, reports). Poses are 4x4 homogeneous numpy arrays named ``T_a_b`` (maps points
expressed in frame ``b`` into frame ``a``).
"""

__version__ = "0.1.0"
