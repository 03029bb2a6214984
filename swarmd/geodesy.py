"""WGS84 <-> local metres, and the one place every frame of the swarm is written down.

Frames
------
WGS84 (lat, lon, alt)
    Geodetic latitude and longitude in degrees (lat in [-90, 90], lon in [-180, 180]) and
    ellipsoidal height in metres, on the WGS84 ellipsoid. What GPS, GLOBAL_POSITION_INT
    (degE7) and GPS_GLOBAL_ORIGIN (degE7, alt in mm) carry.

ECEF (x, y, z)
    Earth-centred, Earth-fixed metres; only an intermediate step here.

Local EN metres (e, n) -- the swarm's frame
    The tangent plane to the ellipsoid at a `GeoFrame` origin: East-North-Up of that origin,
    Up dropped. A WGS84 point is taken at the origin's height and projected orthogonally onto
    the plane, so (lat, lon) alone fixes (e, n): altitude never moves a rover on the map. For the
    workspace the origin is its south-west corner (`workspace_from_corners`). Over 5 km the
    plane's distances differ from geodesic ones by about a millimetre (the tests measure it).
    `swarmd.vehicle.base` positions and velocities are in this frame; yaw there is radians
    counter-clockwise from the frame's East axis ("ENU yaw").

Workspace units
    `swarmd.workspace.Workspace`: EN metres divided by max(width, height). Drivers never see
    them; the daemon core converts.

Compass heading
    Degrees (or centidegrees, as in GLOBAL_POSITION_INT.hdg and VFR_HUD) clockwise from local
    true North, [0, 360). ATTITUDE.yaw is the same angle in radians (NED yaw, in (-pi, pi]).
    ENU yaw = pi/2 - compass heading. Away from the frame origin, local North is turned from the
    frame's +n axis by the meridian convergence (`GeoFrame.convergence`, about dlon * sin(lat):
    7e-4 rad 5 km east of an origin at 45 deg); `GeoFrame` converts vectors and headings with it.

NED (n, e, d)
    North-East-Down metres. MAVLink LOCAL_POSITION_NED and SET_POSITION_TARGET_LOCAL_NED
    (MAV_FRAME_LOCAL_NED) are NED relative to the autopilot's EKF origin (GPS_GLOBAL_ORIGIN),
    which is usually not the workspace origin: the EKF sets it where the vehicle was when GPS got
    good, and it never moves after. ArduPilot does not compute that NED on the ellipsoid: it uses
    an equirectangular projection on a sphere of radius 6378100 m (AP_Common Location:
    get_distance_NE / offset, LOCATION_SCALING_FACTOR and longitude_scale at the mid latitude).
    Its metres are off true metres by up to ~0.3 % (1.7 m per km North at 45 deg), so never add
    an EKF NED offset to EN metres: go through WGS84 with `EkfOrigin` (exactly ArduPilot's
    formulas) and `GeoFrame`, as `GeoFrame.en_from_ekf_ned` / `ekf_ned_from_en` do. Velocities
    in NED are true m/s in local north/east axes; `GeoFrame.local_ne_to_en` turns them into EN.
"""

from __future__ import annotations

import math

from swarmd.workspace import Workspace

# WGS84 defining constants.
WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

# ArduPilot AP_Math: metres per 1e-7 degree on its 6378100 m sphere, times 1e7.
ARDUPILOT_M_PER_DEG = 0.011131884502145034 * 1e7


def _finite(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def _lat(name: str, value: float) -> float:
    v = _finite(name, value)
    if not -90.0 <= v <= 90.0:
        raise ValueError(f"{name} must be a latitude in [-90, 90] degrees, got {value!r}")
    return v


def _lon(name: str, value: float) -> float:
    v = _finite(name, value)
    if not -180.0 <= v <= 180.0:
        raise ValueError(f"{name} must be a longitude in [-180, 180] degrees, got {value!r}")
    return v


def wrap_pi(angle: float) -> float:
    """An angle in radians wrapped to (-pi, pi]."""
    a = math.fmod(angle, 2.0 * math.pi)
    if a <= -math.pi:
        a += 2.0 * math.pi
    elif a > math.pi:
        a -= 2.0 * math.pi
    return a


def wrap_180(degrees: float) -> float:
    """An angle in degrees wrapped to (-180, 180]."""
    a = math.fmod(degrees, 360.0)
    if a <= -180.0:
        a += 360.0
    elif a > 180.0:
        a -= 360.0
    return a


# --- ellipsoid --------------------------------------------------------------------------------


def wgs84_to_ecef(lat: float, lon: float, alt: float = 0.0) -> tuple[float, float, float]:
    phi = math.radians(_lat("lat", lat))
    lam = math.radians(_lon("lon", lon))
    h = _finite("alt", alt)
    s = math.sin(phi)
    n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * s * s)
    return (
        (n + h) * math.cos(phi) * math.cos(lam),
        (n + h) * math.cos(phi) * math.sin(lam),
        (n * (1.0 - WGS84_E2) + h) * s,
    )


def ecef_to_wgs84(x: float, y: float, z: float) -> tuple[float, float, float]:
    """ECEF metres to (lat, lon, alt); iterative, converged to well below 1e-12 rad near Earth."""
    x, y, z = _finite("x", x), _finite("y", y), _finite("z", z)
    p = math.hypot(x, y)
    lam = math.atan2(y, x)
    phi = math.atan2(z, p * (1.0 - WGS84_E2))
    for _ in range(10):
        s = math.sin(phi)
        n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * s * s)
        # The height written this way stays well conditioned at the poles (p -> 0).
        h = p * math.cos(phi) + z * s - WGS84_A * math.sqrt(1.0 - WGS84_E2 * s * s)
        nxt = math.atan2(z, p * (1.0 - WGS84_E2 * n / (n + h)))
        done = abs(nxt - phi) < 1e-15
        phi = nxt
        if done:
            break
    s = math.sin(phi)
    h = p * math.cos(phi) + z * s - WGS84_A * math.sqrt(1.0 - WGS84_E2 * s * s)
    return math.degrees(phi), math.degrees(lam), h


# --- frame conversions ------------------------------------------------------------------------


def en_to_ned(e: float, n: float, u: float = 0.0) -> tuple[float, float, float]:
    """ENU components to NED components (same point or vector, other axis order and sign)."""
    return (n, e, -u)


def ned_to_en(north: float, east: float, down: float = 0.0) -> tuple[float, float]:
    """NED components to EN components; `down` is accepted and dropped."""
    del down
    return (east, north)


def ned_yaw_to_enu_yaw(yaw_ned: float) -> float:
    """NED yaw (radians clockwise from North, as ATTITUDE.yaw) to ENU yaw (CCW from East)."""
    return wrap_pi(math.pi / 2.0 - _finite("yaw_ned", yaw_ned))


def enu_yaw_to_ned_yaw(yaw: float) -> float:
    """ENU yaw (radians CCW from East) to NED yaw (radians clockwise from North, (-pi, pi])."""
    return wrap_pi(math.pi / 2.0 - _finite("yaw", yaw))


def compass_deg_to_yaw(heading_deg: float) -> float:
    """Compass degrees (0 = North, clockwise) to ENU yaw radians in (-pi, pi]."""
    return wrap_pi(math.pi / 2.0 - math.radians(_finite("heading_deg", heading_deg)))


def yaw_to_compass_deg(yaw: float) -> float:
    """ENU yaw radians to compass degrees in [0, 360)."""
    deg = math.fmod(90.0 - math.degrees(_finite("yaw", yaw)), 360.0)
    if deg < 0.0:
        deg += 360.0
    return 0.0 if deg >= 360.0 else deg


def compass_cdeg_to_yaw(heading_cdeg: float) -> float:
    """Compass centidegrees (GLOBAL_POSITION_INT.hdg, VFR_HUD) to ENU yaw radians."""
    return compass_deg_to_yaw(_finite("heading_cdeg", heading_cdeg) / 100.0)


def yaw_to_compass_cdeg(yaw: float) -> int:
    """ENU yaw radians to compass centidegrees, an int in [0, 35999]."""
    return round(yaw_to_compass_deg(yaw) * 100.0) % 36000


# --- ArduPilot's EKF NED ----------------------------------------------------------------------


def _longitude_scale(lat_deg: float) -> float:
    # AP_Common Location::longitude_scale: cos(lat), floored at 0.01 near the poles.
    return max(math.cos(math.radians(lat_deg)), 0.01)


class EkfOrigin:
    """An autopilot's EKF origin, and ArduPilot's own mapping between it and NED metres.

    `ned_from_wgs84` is AP_Common Location::get_distance_NE (equirectangular on a 6378100 m
    sphere, longitude scaled at the mid latitude); `wgs84_from_ned` is its exact inverse, which is
    also what Location::offset computes (it scales at lat + dlat/2). ArduPilot rounds to 1e-7 deg
    (~1 cm); we keep floats.
    """

    __slots__ = ("alt", "lat", "lon")

    def __init__(self, lat: float, lon: float, alt: float = 0.0) -> None:
        self.lat = _lat("lat", lat)
        self.lon = _lon("lon", lon)
        self.alt = _finite("alt", alt)

    def __repr__(self) -> str:
        return f"EkfOrigin(lat={self.lat!r}, lon={self.lon!r}, alt={self.alt!r})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, EkfOrigin):
            return NotImplemented
        return (self.lat, self.lon, self.alt) == (other.lat, other.lon, other.alt)

    def __hash__(self) -> int:
        return hash((self.lat, self.lon, self.alt))

    def ned_from_wgs84(self, lat: float, lon: float) -> tuple[float, float]:
        """(north, east) EKF metres of a WGS84 point."""
        lat = _lat("lat", lat)
        lon = _lon("lon", lon)
        north = (lat - self.lat) * ARDUPILOT_M_PER_DEG
        east = (
            wrap_180(lon - self.lon)
            * ARDUPILOT_M_PER_DEG
            * _longitude_scale((lat + self.lat) / 2.0)
        )
        return north, east

    def wgs84_from_ned(self, north: float, east: float) -> tuple[float, float]:
        """(lat, lon) of a point `north`, `east` EKF metres from the origin."""
        north = _finite("north", north)
        east = _finite("east", east)
        dlat = north / ARDUPILOT_M_PER_DEG
        lat = self.lat + dlat
        if not -90.0 <= lat <= 90.0:
            raise ValueError(f"north={north!r} m from the EKF origin passes a pole")
        lon = self.lon + east / (ARDUPILOT_M_PER_DEG * _longitude_scale(self.lat + dlat / 2.0))
        return lat, wrap_180(lon)


# --- the swarm's tangent plane ----------------------------------------------------------------


class GeoFrame:
    """A local tangent plane (ENU) at a WGS84 origin; see the module docstring for the frames."""

    __slots__ = ("_ecef0", "_rot", "alt", "lat", "lon")

    def __init__(self, lat: float, lon: float, alt: float = 0.0) -> None:
        self.lat = _lat("lat", lat)
        self.lon = _lon("lon", lon)
        self.alt = _finite("alt", alt)
        self._ecef0 = wgs84_to_ecef(self.lat, self.lon, self.alt)
        phi, lam = math.radians(self.lat), math.radians(self.lon)
        sp, cp, sl, cl = math.sin(phi), math.cos(phi), math.sin(lam), math.cos(lam)
        # Rows are the origin's East, North and Up unit vectors in ECEF.
        self._rot = ((-sl, cl, 0.0), (-sp * cl, -sp * sl, cp), (cp * cl, cp * sl, sp))

    def __repr__(self) -> str:
        return f"GeoFrame(lat={self.lat!r}, lon={self.lon!r}, alt={self.alt!r})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GeoFrame):
            return NotImplemented
        return (self.lat, self.lon, self.alt) == (other.lat, other.lon, other.alt)

    def __hash__(self) -> int:
        return hash((self.lat, self.lon, self.alt))

    # 3-D ENU, for completeness and for the 2-D projection below.

    def to_enu(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        x, y, z = wgs84_to_ecef(lat, lon, alt)
        dx, dy, dz = x - self._ecef0[0], y - self._ecef0[1], z - self._ecef0[2]
        r = self._rot
        return (
            r[0][0] * dx + r[0][1] * dy,
            r[1][0] * dx + r[1][1] * dy + r[1][2] * dz,
            r[2][0] * dx + r[2][1] * dy + r[2][2] * dz,
        )

    def from_enu(self, e: float, n: float, u: float) -> tuple[float, float, float]:
        e, n, u = _finite("e", e), _finite("n", n), _finite("u", u)
        r = self._rot
        x = self._ecef0[0] + r[0][0] * e + r[1][0] * n + r[2][0] * u
        y = self._ecef0[1] + r[0][1] * e + r[1][1] * n + r[2][1] * u
        z = self._ecef0[2] + r[1][2] * n + r[2][2] * u
        return ecef_to_wgs84(x, y, z)

    # 2-D map: points taken at the origin's height.

    def to_en(self, lat: float, lon: float) -> tuple[float, float]:
        """(east, north) metres of a WGS84 point in this plane."""
        e, n, _ = self.to_enu(lat, lon, self.alt)
        return e, n

    def to_wgs84(self, e: float, n: float) -> tuple[float, float]:
        """(lat, lon) of the point at the origin's height whose projection is (e, n)."""
        e, n = _finite("e", e), _finite("n", n)
        if math.hypot(e, n) > 1.0e6:
            raise ValueError(f"(e, n) = ({e!r}, {n!r}) is over 1000 km from the frame origin")
        # Start on a sphere's surface below the plane, then correct u until the height is the
        # origin's; u moves almost along the local vertical, so this converges in 2-3 steps.
        u = -(e * e + n * n) / (2.0 * WGS84_A)
        lat, lon, h = self.from_enu(e, n, u)
        for _ in range(8):
            du = self.alt - h
            if abs(du) < 1e-9:
                break
            u += du
            lat, lon, h = self.from_enu(e, n, u)
        return lat, lon

    # Directions away from the origin.

    def convergence(self, lat: float, lon: float) -> float:
        """Angle (rad, CCW positive) from the frame's +n axis to local true North at (lat, lon)."""
        phi, lam = math.radians(_lat("lat", lat)), math.radians(_lon("lon", lon))
        north = (-math.sin(phi) * math.cos(lam), -math.sin(phi) * math.sin(lam), math.cos(phi))
        r = self._rot
        ne = r[0][0] * north[0] + r[0][1] * north[1]
        nn = r[1][0] * north[0] + r[1][1] * north[1] + r[1][2] * north[2]
        return math.atan2(-ne, nn)

    def local_ne_to_en(
        self, lat: float, lon: float, v_north: float, v_east: float
    ) -> tuple[float, float]:
        """A vector in local (north, east) axes at (lat, lon) (e.g. NED velocity) to frame EN."""
        g = self.convergence(lat, lon)
        c, s = math.cos(g), math.sin(g)
        return (v_east * c - v_north * s, v_east * s + v_north * c)

    def en_to_local_ne(self, lat: float, lon: float, v_e: float, v_n: float) -> tuple[float, float]:
        """A frame EN vector to local (north, east) axes at (lat, lon)."""
        g = self.convergence(lat, lon)
        c, s = math.cos(g), math.sin(g)
        return (v_n * c - v_e * s, v_e * c + v_n * s)

    def yaw_from_compass(self, lat: float, lon: float, heading_deg: float) -> float:
        """Compass degrees at (lat, lon) to yaw in this frame (rad CCW from its +e axis)."""
        return wrap_pi(compass_deg_to_yaw(heading_deg) + self.convergence(lat, lon))

    def compass_from_yaw(self, lat: float, lon: float, yaw: float) -> float:
        """Yaw in this frame to compass degrees [0, 360) at (lat, lon)."""
        return yaw_to_compass_deg(wrap_pi(_finite("yaw", yaw) - self.convergence(lat, lon)))

    # The autopilot's EKF NED, through WGS84.

    def en_from_ekf_ned(self, origin: EkfOrigin, north: float, east: float) -> tuple[float, float]:
        """LOCAL_NED metres (relative to `origin`) to (e, n) metres in this frame."""
        return self.to_en(*origin.wgs84_from_ned(north, east))

    def ekf_ned_from_en(self, origin: EkfOrigin, e: float, n: float) -> tuple[float, float]:
        """(e, n) metres in this frame to LOCAL_NED (north, east) relative to `origin`."""
        return origin.ned_from_wgs84(*self.to_wgs84(e, n))


def workspace_from_corners(
    sw_lat: float, sw_lon: float, ne_lat: float, ne_lon: float, alt: float = 0.0
) -> tuple[GeoFrame, Workspace]:
    """The frame at the south-west corner and the E/N-aligned workspace reaching the NE corner.

    The workspace is the rectangle [0, e_ne] x [0, n_ne] of the NE corner's (e, n) in the frame,
    so the SW and NE corners are exact. Because meridians converge, the lat/lon box's other two
    corners land slightly off the rectangle's (about 2 m at 45 deg for a 5 km square).
    """
    sw_lat = _lat("sw_lat", sw_lat)
    sw_lon = _lon("sw_lon", sw_lon)
    ne_lat = _lat("ne_lat", ne_lat)
    ne_lon = _lon("ne_lon", ne_lon)
    if ne_lat <= sw_lat:
        raise ValueError(f"ne_lat must be north of sw_lat, got ne_lat={ne_lat!r} <= {sw_lat!r}")
    if not 0.0 < wrap_180(ne_lon - sw_lon) < 180.0:
        raise ValueError(f"ne_lon must be east of sw_lon, got ne_lon={ne_lon!r}, sw_lon={sw_lon!r}")
    frame = GeoFrame(sw_lat, sw_lon, alt)
    width, height = frame.to_en(ne_lat, ne_lon)
    if width <= 0.0:
        raise ValueError(f"ne_lon={ne_lon!r} does not lie east of the SW corner in its plane")
    if height <= 0.0:
        raise ValueError(f"ne_lat={ne_lat!r} does not lie north of the SW corner in its plane")
    return frame, Workspace(width=width, height=height)
