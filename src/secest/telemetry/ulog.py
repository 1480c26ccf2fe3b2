"""PX4 flight logs (ULog) read with pyulog: the topics a replay needs, as plain arrays.

Times are seconds since the start of the log. Measurements are moved back by the delay PX4's
EKF2 assumes for them (``EKF2_GPS_DELAY``, ``EKF2_BARO_DELAY``, ``EKF2_RNG_DELAY``,
``EKF2_EV_DELAY``), so each sample is stamped with the time it describes. Both GPS schemas are
read: the older ``vehicle_gps_position`` (``lat``/``lon`` in 1e-7 degrees, ``alt`` in mm) and
``sensor_gps`` / newer ``vehicle_gps_position`` (``latitude_deg``, ``altitude_msl_m``).
pyulog is an optional extra: ``pip install 'secest[ulog]'``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._validation import InputError, freeze_arrays

__all__ = ["FlightLog", "GpsSeries", "Series", "read_ulog", "TOPICS"]

#: Topics the replay reads (anything else in the log is skipped while parsing).
TOPICS = (
    "sensor_combined",
    "vehicle_attitude",
    "vehicle_gps_position",
    "sensor_gps",
    "vehicle_air_data",
    "distance_sensor",
    "vehicle_visual_odometry",
    "vehicle_local_position",
)
#: The first bytes of every ULog file ("ULog", 0x01, 0x12, 0x35).
ULOG_MAGIC = b"ULog\x01\x12\x35"
#: distance_sensor.orientation of a downward-facing sensor (ROTATION_DOWNWARD_FACING).
DOWNWARD = 25
#: Fix types that count as a position fix (3D fix and better).
MIN_FIX = 3
EARTH_RADIUS = 6_371_000.0  # m, PX4's CONSTANTS_RADIUS_OF_EARTH
DEFAULT_DELAYS_MS = {"gps": 110.0, "baro": 0.0, "range": 5.0, "vio": 0.0}
_DELAY_PARAMS = {"gps": "EKF2_GPS_DELAY", "baro": "EKF2_BARO_DELAY", "range": "EKF2_RNG_DELAY",
                 "vio": "EKF2_EV_DELAY"}


@dataclass(frozen=True, slots=True)
class Series:
    """Samples of one source: ``t`` (s), ``pos`` and ``vel`` (NED, m and m/s; NaN = not given)."""

    name: str
    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray

    def __post_init__(self) -> None:
        freeze_arrays(self, "t", "pos", "vel")


@dataclass(frozen=True, slots=True)
class GpsSeries:
    """One GPS receiver: positions in the reference's local NED frame, delay removed."""

    name: str
    topic: str
    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    fix_type: np.ndarray

    def __post_init__(self) -> None:
        freeze_arrays(self, "t", "pos", "vel", "fix_type")


@dataclass(frozen=True, slots=True)
class FlightLog:
    """What a replay needs from a ULog (times in s since the log's start).

    ``baro`` and ``range`` carry the altitude ``−h`` (NED down) in ``pos[:, 2]``, with an
    unknown offset (relative sensors); ``vio`` (visual odometry) is likewise relative.
    """

    path: str
    duration: float
    imu_t: np.ndarray
    accel_body: np.ndarray
    accel_clipping: np.ndarray | None
    att_t: np.ndarray
    att_q: np.ndarray
    gps: tuple[GpsSeries, ...]
    baro: Series | None
    range: Series | None
    vio: Series | None
    reference: Series
    params: dict = field(default_factory=dict)
    delays_ms: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        freeze_arrays(self, "imu_t", "accel_body", "accel_clipping", "att_t", "att_q")

    @property
    def imu_rate(self) -> float:
        """Median IMU rate in Hz."""
        if self.imu_t.size < 2:
            return 0.0
        return float(1.0 / np.median(np.diff(self.imu_t)))


def _pyulog():
    try:
        import pyulog
    except ImportError as err:
        raise ImportError("reading ULog files needs pyulog: pip install 'secest[ulog]'") from err
    return pyulog


def _vec(data: dict, names: list[str]) -> np.ndarray | None:
    if not all(n in data for n in names):
        return None
    return np.column_stack([np.asarray(data[n], dtype=float) for n in names])


def read_ulog(path: str | os.PathLike) -> FlightLog:
    """Read the replay's topics from a ULog file.

    Raises
    ------
    ImportError
        Without pyulog.
    InputError
        If the file cannot be parsed, or lacks the IMU (``sensor_combined``), the attitude
        (``vehicle_attitude``), a GPS topic, or the reference (``vehicle_local_position``).
    """
    pyulog = _pyulog()
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file" if not path.exists() else
                         f"{path}: is not a file; expected a ULog (.ulg)")
    with path.open("rb") as fh:
        if fh.read(len(ULOG_MAGIC)) != ULOG_MAGIC:
            raise InputError(f"{path}: not a readable ULog file (no ULog header)")
        fh.seek(0)
        try:
            log = pyulog.ULog(fh, list(TOPICS))
        except Exception as err:  # pyulog raises assorted errors on a damaged file
            raise InputError(
                f"{path}: not a readable ULog file ({type(err).__name__}: {err})"
            ) from err
    start = log.start_timestamp
    params = dict(log.initial_parameters)
    delays = {k: float(params.get(p, DEFAULT_DELAYS_MS[k])) for k, p in _DELAY_PARAMS.items()}
    topics: dict[str, list] = {}
    for d in log.data_list:
        topics.setdefault(d.name, []).append(d)

    def seconds(us) -> np.ndarray:
        return (np.asarray(us, dtype=np.int64) - start) / 1e6

    def need(name: str):
        if name not in topics:
            raise InputError(f"{path}: no {name} topic; a replay needs it")
        return topics[name][0].data

    imu = need("sensor_combined")
    accel = _vec(imu, [f"accelerometer_m_s2[{i}]" for i in range(3)])
    if accel is None:
        raise InputError(f"{path}: sensor_combined has no accelerometer_m_s2")
    imu_t = seconds(imu["timestamp"])
    if "accelerometer_timestamp_relative" in imu:
        rel = np.asarray(imu["accelerometer_timestamp_relative"], dtype=float)
        ok = np.abs(rel) < 1e6  # RELATIVE_TIMESTAMP_INVALID is INT32_MAX
        imu_t = imu_t + np.where(ok, rel, 0.0) / 1e6
    clipping = None
    if "accelerometer_clipping" in imu:
        clipping = np.asarray(imu["accelerometer_clipping"]).astype(np.int64)
    att = need("vehicle_attitude")
    att_q = _vec(att, [f"q[{i}]" for i in range(4)])

    lp = need("vehicle_local_position")
    ref_t = seconds(lp["timestamp"])
    ref_pos = _vec(lp, ["x", "y", "z"])
    ref_vel = _vec(lp, ["vx", "vy", "vz"])
    origin = None
    if all(k in lp for k in ("ref_lat", "ref_lon", "ref_alt")):
        origin = (float(lp["ref_lat"][-1]), float(lp["ref_lon"][-1]), float(lp["ref_alt"][-1]))

    gps = []
    for topic in ("vehicle_gps_position", "sensor_gps"):
        for d in topics.get(topic, []):
            g = _gps(d.data, topic, d.multi_id, seconds, delays["gps"] / 1e3, origin)
            if g is not None:
                origin = origin or g[1]
                gps.append(g[0])
    if not gps:
        raise InputError(f"{path}: no GPS topic (vehicle_gps_position or sensor_gps) with "
                         "positions; a replay needs one")
    # one receiver may be logged under both topics: keep the first of identical series
    unique: list[GpsSeries] = []
    for g in gps:
        if not any(u.t.shape == g.t.shape and np.allclose(u.t, g.t) for u in unique):
            unique.append(g)
    unique = [_renamed(g, f"gps{i}") for i, g in enumerate(unique)]

    baro = None
    if "vehicle_air_data" in topics:
        a = topics["vehicle_air_data"][0].data
        t = seconds(a["timestamp"]) - delays["baro"] / 1e3
        pos = np.full((t.size, 3), np.nan)
        pos[:, 2] = -np.asarray(a["baro_alt_meter"], dtype=float)
        baro = Series("baro", t, pos, np.full((t.size, 3), np.nan))
    rng = None
    for d in topics.get("distance_sensor", []):
        r = d.data
        if "orientation" in r and not np.any(np.asarray(r["orientation"]) == DOWNWARD):
            continue
        dist = np.asarray(r["current_distance"], dtype=float)
        ok = (dist >= np.asarray(r["min_distance"])) & (dist <= np.asarray(r["max_distance"]))
        if "orientation" in r:
            ok &= np.asarray(r["orientation"]) == DOWNWARD
        if "signal_quality" in r:
            ok &= np.asarray(r["signal_quality"]) != 0  # 0: invalid; -1: unknown
        t = seconds(r["timestamp"])[ok] - delays["range"] / 1e3
        pos = np.full((t.size, 3), np.nan)
        pos[:, 2] = -dist[ok]  # tilt is corrected by the replay, which knows the attitude
        rng = Series("range", t, pos, np.full((t.size, 3), np.nan))
        break
    vio = None
    if "vehicle_visual_odometry" in topics:
        v = topics["vehicle_visual_odometry"][0].data
        pos = _vec(v, [f"position[{i}]" for i in range(3)])
        vel = _vec(v, [f"velocity[{i}]" for i in range(3)])
        if pos is None:  # the older schema: x, y, z, vx, vy, vz
            pos, vel = _vec(v, ["x", "y", "z"]), _vec(v, ["vx", "vy", "vz"])
        frame = v.get("pose_frame", v.get("local_frame"))
        if pos is not None and (frame is None or np.all(np.asarray(frame) <= 1)):  # NED only
            t = seconds(v["timestamp"]) - delays["vio"] / 1e3
            vel = np.full_like(pos, np.nan) if vel is None else vel
            vio = Series("vio", t, pos, vel)
    return FlightLog(
        path=str(path),
        duration=(log.last_timestamp - start) / 1e6,
        imu_t=imu_t,
        accel_body=accel,
        accel_clipping=clipping,
        att_t=seconds(att["timestamp"]),
        att_q=att_q,
        gps=tuple(unique),
        baro=baro,
        range=rng,
        vio=vio,
        reference=Series("reference", ref_t, ref_pos, ref_vel),
        params=params,
        delays_ms=delays,
    )


def _renamed(g: GpsSeries, name: str) -> GpsSeries:
    return GpsSeries(name, g.topic, g.t.copy(), g.pos.copy(), g.vel.copy(), g.fix_type.copy())


def _gps(data: dict, topic: str, multi_id: int, seconds, delay_s: float, origin):
    """One GPS topic instance in local NED (origin: (lat°, lon°, alt m)), or None."""
    if "latitude_deg" in data:  # sensor_gps and PX4 >= 1.14's vehicle_gps_position: degrees
        lat = np.asarray(data["latitude_deg"], dtype=float)
        lon = np.asarray(data["longitude_deg"], dtype=float)
        alt = np.asarray(data["altitude_msl_m"], dtype=float)
    elif "lat" in data:  # older schema: 1e-7 degrees and millimetres
        lat = np.asarray(data["lat"], dtype=float) * 1e-7
        lon = np.asarray(data["lon"], dtype=float) * 1e-7
        alt = np.asarray(data["alt"], dtype=float) * 1e-3
    else:
        return None
    fix = np.asarray(data.get("fix_type", np.full(lat.size, MIN_FIX)), dtype=np.int64)
    good = fix >= MIN_FIX
    if origin is None:
        if not good.any():
            origin = (float(lat[0]), float(lon[0]), float(alt[0]))
        else:
            i = int(np.flatnonzero(good)[0])
            origin = (float(lat[i]), float(lon[i]), float(alt[i]))
    north, east = project(lat, lon, origin[0], origin[1])
    pos = np.column_stack([north, east, -(alt - origin[2])])
    vel = _vec(data, ["vel_n_m_s", "vel_e_m_s", "vel_d_m_s"])
    if vel is None:
        vel = np.full_like(pos, np.nan)
    elif "vel_ned_valid" in data:
        vel[np.asarray(data["vel_ned_valid"]) == 0] = np.nan
    pos[~good] = np.nan
    vel[~good] = np.nan
    t = seconds(data["timestamp"]) - delay_s
    name = f"{topic}[{multi_id}]"
    return GpsSeries(name, topic, t, pos, vel, fix), origin


def project(lat: np.ndarray, lon: np.ndarray, lat0: float, lon0: float):
    """Azimuthal equidistant projection about (lat0, lon0), as PX4's ``MapProjection``:
    (north, east) in metres."""
    la, lo = np.radians(lat), np.radians(lon)
    la0, lo0 = np.radians(lat0), np.radians(lon0)
    cos_c = np.sin(la0) * np.sin(la) + np.cos(la0) * np.cos(la) * np.cos(lo - lo0)
    c = np.arccos(np.clip(cos_c, -1.0, 1.0))
    k = np.where(np.abs(c) > 1e-12, c / np.where(np.abs(c) > 1e-12, np.sin(c), 1.0), 1.0)
    north = k * (np.cos(la0) * np.sin(la) - np.sin(la0) * np.cos(la) * np.cos(lo - lo0))
    east = k * np.cos(la) * np.sin(lo - lo0)
    return north * EARTH_RADIUS, east * EARTH_RADIUS
