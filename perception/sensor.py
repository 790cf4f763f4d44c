"""A synthetic iCub fingertip: taps on an edge at any angle and offset.

No real iCub edge dataset is public, so the library ships a physical sensor model instead. One tap is
simulated in five stages, each a documented parameter group of :class:`SensorParams`:

1. **Contact geometry.** The fingertip pad is a curved surface (an elliptic paraboloid, the effective shape of
   the 14.5 x 13 mm fingertip after its 2 mm foam) pressed along its normal onto a flat object bounded by a
   straight edge. The edge has an *angle* (the direction of its outward normal, from the object into the
   air, in the fingertip's plan frame) and the fingertip an *offset* (the protocol's displacement from full
   contact; the edge lies under the pad centre at ``edge_offset_mm``). Where the pad is over the object and
   deeper than the pad's gap at that point, the foam is indented; pressure is proportional to indentation,
   and concentrated near the object's corner, as on any indenter pressed over an edge.
2. **Receptive fields.** Each of the 12 taxels (positions from the FTX2 board description, see
   ``docs/icub-fingertip.md``) integrates pressure through a Gaussian receptive field; the fields overlap, as
   the 4 mm pads sit 5 mm apart under 2 mm of foam that spreads load. A taxel whose normal is tilted away
   from the pressing direction (the side and tip taxels) couples less of the load.
3. **Tap dynamics.** The z axis presses, holds and releases within the 2 s tap sampled at 50 Hz. The foam is
   viscoelastic: its response lags the press (first-order lag) and relaxes a little under a held strain.
4. **The imprecise z axis.** The thesis robot's LEGO NXT z axis does not reach the same depth twice: each
   tap's depth and timing vary, and each collection session has its own depth bias. The object is also
   placed a fraction of a millimetre differently in each session.
5. **Electronics.** Each taxel has its own sensitivity (fixed for the sensor, drifting slightly between
   sessions); the capacitive reading saturates softly below 255; sensor noise of a few counts is added and
   the result quantised to the 8-bit compensated scale (0 = no contact).

Randomness comes only from explicitly passed :class:`numpy.random.Generator` objects, in the order stated
on each method, so a run can be reproduced anywhere (the live ``sim_world`` module calls the same methods).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np
import numpy.typing as npt

from perception.dataset import TactileDataset
from tactile_mw.errors import ConfigError

FloatArray = npt.NDArray[np.float64]

#: Taxel centres (x, z) in the fingertip frame, mm: -x toward the tip, z across the pad (FTX2 board).
ICUB_TAXEL_XZ_MM: tuple[tuple[float, float], ...] = (
    (-10.3, -3.8),
    (-10.3, 0.0),
    (-10.3, 3.8),
    (-12.5, 4.4),
    (-12.5, -4.4),
    (-14.1, 3.8),
    (-14.1, 0.0),
    (-14.1, -3.8),
    (-18.7, -2.5),
    (-18.7, 0.0),
    (-18.7, 2.5),
    (-20.9, 0.0),
)
#: The y component (along the pad normal, the pressing direction) of each taxel's unit normal.
ICUB_TAXEL_NORMAL_Y: tuple[float, ...] = (0.5, 1.0, 0.5, 0.0, 0.0, 0.5, 1.0, 0.5, 0.47, 0.866, 0.47, 0.0)


@dataclass(frozen=True)
class SensorParams:
    """Every parameter of the synthetic fingertip and of the collection protocol, with the reason for it.

    Values are the calibrated defaults (see ``docs/perception-library.md``, "Calibration"): they put the
    data in the thesis's regime, neither trivially separable nor hopeless.
    """

    # --- 1. contact geometry ---------------------------------------------------------------------------
    taxel_xz_mm: tuple[tuple[float, float], ...] = ICUB_TAXEL_XZ_MM
    """Taxel centres in the plan of the pad (x along the finger, z across), from the FTX2 board."""
    taxel_normal_y: tuple[float, ...] = ICUB_TAXEL_NORMAL_Y
    """Cosine between each taxel's normal and the pressing direction (FTX2 board)."""
    pad_centre_x_mm: float = -14.6
    """The fingertip's centre along x: the centroid of the taxel layout. Offsets are measured from it."""
    pad_radius_along_mm: float = 22.0
    """Effective radius of curvature of the pad along the finger. The 2 mm foam and the conductive skin
    flatten the contact, so the effective pad is flatter than the core: with a 2.5 mm press the contact
    spans about 20 mm along the finger, so every taxel is loaded on the flat and the edge is sensed over
    the middle 12 mm of the 18 mm range."""
    pad_radius_across_mm: float = 10.0
    """Effective radius across the finger (13 mm wide), flattened likewise: contact about 14 mm wide."""
    edge_concentration: float = 2.0
    """Extra pressure along the object's corner, relative to the indentation pressure: a corner pressed
    into foam carries a line load (stress concentration), so a taxel right under the edge reads more than
    one on the flat. This ridge is the most angle-specific feature of a tap."""
    edge_concentration_length_mm: float = 0.5
    """Decay length of the corner's line load: a quarter of the foam thickness (a sharp moulded edge)."""
    edge_runout_mm: float = 0.4
    """Standard deviation of the collection object's edge position around its rim (runout, chips, burrs of
    a moulded plastic disc), per collection angle. The thesis collected each angle at a different place on
    one disc (Fig. 3.7), so each angle row carries its place's irregularity; shared by both sessions, as the
    same object was used."""
    edge_sharpness_sigma: float = 0.5
    """Log-normal spread of the corner's line load around the rim (a locally rounder or sharper edge), per
    collection angle; shared by both sessions."""
    grid_step_mm: float = 0.4
    """Resolution of the pressure field integrated by the receptive fields: well below their width."""

    # --- 2. receptive fields ---------------------------------------------------------------------------
    receptive_field_mm: float = 1.2
    """Standard deviation of each taxel's Gaussian receptive field: the 4 mm pad (a 1 mm standard
    deviation) widened by the foam spreading load; fields of neighbours 5 mm apart overlap at 1.2 mm."""
    min_normal_coupling: float = 0.5
    """Load coupled by a taxel whose normal is perpendicular to the press (side and tip taxels), relative to
    one facing it; coupling grows linearly with the normal's cosine up to 1."""

    # --- 3. tap dynamics -------------------------------------------------------------------------------
    sample_rate_hz: float = 50.0
    """The iCub skin publishes at 50 Hz."""
    n_samples: int = 100
    """2 s taps at 50 Hz, as in the thesis (12 x 100 per tap)."""
    contact_time_s: float = 0.05
    """When the pad first touches, from the start of the 2 s recording (the recording is triggered by the
    tap command, just before contact)."""
    press_time_s: float = 0.15
    """Duration of the press to full depth: the tap is a quick palpation."""
    hold_time_s: float = 1.6
    """Duration held at full depth: most of the tap, so most samples carry the contact pattern. Eq. 3.5
    averages over all samples, so samples taken before contact or in the ramps dilute every tap's evidence;
    a long hold is what makes a few taps enough."""
    release_time_s: float = 0.1
    """Duration of the release; the last 0.1 s record the pad lifting off and in the air."""
    foam_lag_s: float = 0.05
    """Time constant of the foam's first-order lag behind the press (silicone foams: tens of ms)."""
    relaxation_fraction: float = 0.03
    """Fraction of the response lost by stress relaxation while the strain is held (a few per cent for
    silicone foam over a second)."""
    relaxation_time_s: float = 0.6
    """Time constant of that relaxation."""

    # --- 4. the imprecise z axis and the two sessions --------------------------------------------------
    press_depth_mm: float = 2.5
    """Nominal indentation at hold: the pad's foam (2 mm) and skin compressed most of the way, so the whole
    pad is loaded on the flat."""
    depth_jitter_mm: float = 0.03
    """Tap-to-tap standard deviation of the depth: the NXT z axis is imprecise (thesis, section 3.2.1); its
    servo stops within about one encoder step of the target. This is the main source of the difference
    between two taps of the same class, and with it of the classifier's errors: 0.03 mm puts the
    single-tap angle error at the centre at 3-4 degrees; 0.1 mm would double it and make decisions slow."""
    session_depth_sigma_mm: float = 0.04
    """Standard deviation of each session's depth bias: the z axis is re-zeroed between sessions."""
    timing_jitter_s: float = 0.04
    """Standard deviation of the contact time: the NXT's start-up latency varies (two samples)."""
    session_edge_shift_sigma_mm: float = 0.02
    """Standard deviation of the object's placement along the edge normal between sessions: the object is
    left in place and the Cartesian robot repeats positions to about 20 um."""
    session_rotation_sigma_deg: float = 0.0
    """Standard deviation of the fingertip's mounting angle on the z axis, per session. Zero by default:
    the thesis's two sessions used one mounting. A degree of twist makes test edges fall between the
    training angles, raising errors and slowing decisions; set it to study that robustness."""

    # --- 5. electronics --------------------------------------------------------------------------------
    counts_per_mm: float = 100.0
    """Compensated counts per mm of indentation under a facing taxel: before saturation a full press reads
    about 250, so the 8-bit range is used (the iCub skin after skinManager's compensation)."""
    taxel_sensitivity_sigma: float = 0.25
    """Log-normal spread of taxel sensitivities (fixed per sensor): capacitive taxels differ by tens of per
    cent, which gives the thesis's data its uneven, "not smooth" look (section 3.3)."""
    session_sensitivity_drift: float = 0.01
    """Log-normal drift of each taxel's sensitivity between sessions (temperature, baseline compensation):
    about 1 per cent over the short time between the two collections."""
    saturation_counts: float = 250.0
    """Soft saturation of the 8-bit reading: ``S * tanh(x / S)``, so strong presses compress rather than
    clip."""
    noise_counts: float = 1.0
    """Standard deviation of sensor noise: skinManager's touch threshold of about 1 count above baseline
    implies noise of a count or two."""

    # --- collection protocol (thesis section 3.3) ------------------------------------------------------
    angle_step_deg: float = 5.0
    """Edge angles are collected every 5 degrees around the object: 72 angles."""
    n_positions: int = 18
    """Position classes per angle (18 x 1 mm from full contact to the air)."""
    taps_per_position: int = 5
    """Taps grouped in one position class (5 taps 0.2 mm apart)."""
    range_mm: float = 18.0
    """Distance covered from full contact on the flat to the air."""
    edge_offset_mm: float | None = None
    """Offset at which the edge lies under the pad centre; None: the centre of the middle position class
    (9.4 mm, the thesis's "9 mm" class), so the central classes straddle the edge."""

    def __post_init__(self) -> None:
        positive = [
            "pad_radius_along_mm",
            "pad_radius_across_mm",
            "edge_concentration_length_mm",
            "grid_step_mm",
            "receptive_field_mm",
            "sample_rate_hz",
            "press_time_s",
            "release_time_s",
            "foam_lag_s",
            "relaxation_time_s",
            "press_depth_mm",
            "counts_per_mm",
            "saturation_counts",
            "angle_step_deg",
            "range_mm",
        ]
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise ConfigError(f"sensor.{name}: must be a positive number, got {value!r}")
        non_negative = [
            "edge_concentration",
            "edge_runout_mm",
            "edge_sharpness_sigma",
            "min_normal_coupling",
            "contact_time_s",
            "hold_time_s",
            "relaxation_fraction",
            "depth_jitter_mm",
            "session_depth_sigma_mm",
            "timing_jitter_s",
            "session_edge_shift_sigma_mm",
            "session_rotation_sigma_deg",
            "taxel_sensitivity_sigma",
            "session_sensitivity_drift",
            "noise_counts",
        ]
        for name in non_negative:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value >= 0):
                raise ConfigError(f"sensor.{name}: must be a non-negative number, got {value!r}")
        for name in ("n_samples", "n_positions", "taps_per_position"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"sensor.{name}: must be a positive integer, got {value!r}")
        if len(self.taxel_xz_mm) != len(self.taxel_normal_y) or not self.taxel_xz_mm:
            raise ConfigError("sensor.taxel_normal_y: needs one value per taxel of sensor.taxel_xz_mm")
        if self.min_normal_coupling > 1.0 or self.relaxation_fraction >= 1.0:
            raise ConfigError("sensor.min_normal_coupling must be <= 1 and sensor.relaxation_fraction < 1")
        n_angles = 360.0 / self.angle_step_deg
        if abs(n_angles - round(n_angles)) > 1e-9:
            raise ConfigError(f"sensor.angle_step_deg: must divide 360, got {self.angle_step_deg}")
        end = self.contact_time_s + self.press_time_s + self.hold_time_s + self.release_time_s
        if end > self.n_samples / self.sample_rate_hz:
            raise ConfigError("sensor: contact + press + hold + release times exceed the tap duration")

    # --- derived protocol quantities -------------------------------------------------------------------
    @property
    def n_taxels(self) -> int:
        return len(self.taxel_xz_mm)

    @property
    def angles_deg(self) -> FloatArray:
        n_angles = round(360.0 / self.angle_step_deg)
        return np.arange(n_angles, dtype=np.float64) * self.angle_step_deg

    @property
    def offsets_mm(self) -> FloatArray:
        n_taps = self.n_positions * self.taps_per_position
        return np.arange(n_taps, dtype=np.float64) * (self.range_mm / n_taps)

    @property
    def resolved_edge_offset_mm(self) -> float:
        if self.edge_offset_mm is not None:
            return float(self.edge_offset_mm)
        middle = self.n_positions // 2
        offsets = self.offsets_mm.reshape(self.n_positions, self.taps_per_position)
        return float(offsets[middle].mean())

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready parameters (recorded in each dataset's ``meta``)."""
        data = asdict(self)
        data["taxel_xz_mm"] = [list(xz) for xz in self.taxel_xz_mm]
        data["taxel_normal_y"] = list(self.taxel_normal_y)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SensorParams:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"sensor: unknown parameter(s) {', '.join(unknown)}")
        values = dict(data)
        if "taxel_xz_mm" in values:
            values["taxel_xz_mm"] = tuple(tuple(float(c) for c in xz) for xz in values["taxel_xz_mm"])
        if "taxel_normal_y" in values:
            values["taxel_normal_y"] = tuple(float(c) for c in values["taxel_normal_y"])
        return cls(**values)


@dataclass(frozen=True)
class SessionCondition:
    """What differs between two collection sessions with the same sensor."""

    depth_bias_mm: float = 0.0
    """Added to every tap's depth in this session."""
    edge_shift_mm: float = 0.0
    """The object sits this much further along the edge normal (toward the air) than nominal."""
    sensitivity_drift: tuple[float, ...] = field(default_factory=tuple)
    """Multiplicative sensitivity of each taxel in this session; empty means 1 for every taxel."""
    rotation_deg: float = 0.0
    """The fingertip is twisted by this much: an edge at nominal angle a meets it at a + rotation."""


class FingertipSensor:
    """The synthetic fingertip: deterministic geometry and sensitivities, stochastic taps.

    ``rng`` draws the sensor's taxel sensitivities (one log-normal per taxel, in taxel order) once, at
    construction: the same seed is the same physical sensor.
    """

    def __init__(self, params: SensorParams | None = None, *, rng: np.random.Generator) -> None:
        self.params = params if params is not None else SensorParams()
        p = self.params
        self.taxel_sensitivity: FloatArray = np.exp(
            p.taxel_sensitivity_sigma * rng.standard_normal(p.n_taxels)
        )
        n_rim = round(360.0 / p.angle_step_deg)
        self.rim_runout_mm: FloatArray = p.edge_runout_mm * rng.standard_normal(n_rim)
        self.rim_sharpness: FloatArray = np.exp(p.edge_sharpness_sigma * rng.standard_normal(n_rim))
        normal_y = np.clip(np.asarray(p.taxel_normal_y, dtype=np.float64), 0.0, 1.0)
        self.normal_coupling: FloatArray = p.min_normal_coupling + (1.0 - p.min_normal_coupling) * normal_y
        self._build_grid()
        self._build_time_profile()

    # --- construction ------------------------------------------------------------------------------------
    def _build_grid(self) -> None:
        p = self.params
        max_depth = self.max_depth_mm
        # The pad can only touch where its gap is below the deepest press; integrate over that ellipse plus
        # nothing else (the receptive fields see zero pressure outside it).
        half_u = np.sqrt(2.0 * p.pad_radius_along_mm * max_depth)
        half_v = np.sqrt(2.0 * p.pad_radius_across_mm * max_depth)
        u = np.arange(-half_u, half_u + 1e-9, p.grid_step_mm)
        v = np.arange(-half_v, half_v + 1e-9, p.grid_step_mm)
        uu, vv = np.meshgrid(u - u.mean(), v - v.mean(), indexing="ij")
        gap = uu**2 / (2.0 * p.pad_radius_along_mm) + vv**2 / (2.0 * p.pad_radius_across_mm)
        keep = gap < max_depth
        self.grid_uv: FloatArray = np.stack([uu[keep], vv[keep]], axis=1)  # relative to the pad centre
        self.grid_gap: FloatArray = gap[keep]
        taxels = np.asarray(p.taxel_xz_mm, dtype=np.float64) - np.array([p.pad_centre_x_mm, 0.0])
        squared = ((self.grid_uv[:, None, :] - taxels[None, :, :]) ** 2).sum(axis=2)
        weights = np.exp(-squared / (2.0 * p.receptive_field_mm**2))
        # Normalised as a density, so a uniform indentation of 1 mm reads counts_per_mm under a taxel.
        cell_area = p.grid_step_mm**2
        weights *= cell_area / (2.0 * np.pi * p.receptive_field_mm**2)
        self.receptive_fields: FloatArray = weights  # (n_grid, n_taxels)
        self.depth_levels: FloatArray = np.linspace(0.0, max_depth, 33)

    def _build_time_profile(self) -> None:
        p = self.params
        self.sample_times_s: FloatArray = np.arange(p.n_samples, dtype=np.float64) / p.sample_rate_hz

    @property
    def max_depth_mm(self) -> float:
        """Depths are clipped here: five standard deviations of the combined jitter beyond nominal."""
        p = self.params
        spread = np.hypot(p.depth_jitter_mm, p.session_depth_sigma_mm)
        return float(p.press_depth_mm + 5.0 * spread + 1e-6)

    # --- sessions ------------------------------------------------------------------------------------------
    def draw_session(self, rng: np.random.Generator) -> SessionCondition:
        """One collection session's conditions. Draws, in order: depth bias (1 normal), edge shift
        (1 normal), sensitivity drift (one normal per taxel), rotation (1 normal)."""
        p = self.params
        bias = float(p.session_depth_sigma_mm * rng.standard_normal())
        shift = float(p.session_edge_shift_sigma_mm * rng.standard_normal())
        drift = np.exp(p.session_sensitivity_drift * rng.standard_normal(p.n_taxels))
        rotation = float(p.session_rotation_sigma_deg * rng.standard_normal())
        return SessionCondition(bias, shift, tuple(float(d) for d in drift), rotation)

    # --- the physics ---------------------------------------------------------------------------------------
    def static_response(
        self, angles_deg: npt.ArrayLike, offsets_mm: npt.ArrayLike, session: SessionCondition | None = None
    ) -> FloatArray:
        """Quasi-static taxel response (counts before sensitivity and saturation) at every depth level.

        Returns shape (n_poses, n_depth_levels, n_taxels) for the poses given by broadcasting
        ``angles_deg`` and ``offsets_mm``.
        """
        p = self.params
        session = session if session is not None else SessionCondition()
        angles, offsets = np.broadcast_arrays(
            np.atleast_1d(np.asarray(angles_deg, dtype=np.float64)),
            np.atleast_1d(np.asarray(offsets_mm, dtype=np.float64)),
        )
        runout = self._around_rim(self.rim_runout_mm, angles)
        sharpness = self._around_rim(self.rim_sharpness, angles)
        theta = np.deg2rad(angles + session.rotation_deg)
        normal = np.stack([np.cos(theta), np.sin(theta)], axis=1)  # (n, 2) outward edge normal
        # Signed distance of each grid point from the edge, positive over the air.
        centre_to_edge = offsets - p.resolved_edge_offset_mm - session.edge_shift_mm - runout
        signed = self.grid_uv @ normal.T + centre_to_edge[None, :]  # (n_grid, n)
        over_object = signed < 0.0
        corner = np.exp(-np.abs(signed) / p.edge_concentration_length_mm)
        concentration = 1.0 + p.edge_concentration * sharpness[None, :] * corner
        load = np.where(over_object, concentration, 0.0).T  # (n, n_grid)
        indentation = np.maximum(self.depth_levels[:, None] - self.grid_gap[None, :], 0.0)  # (L, n_grid)
        # pressure(n, L, g) = load(n, g) * indentation(L, g); the taxels integrate it over g.
        pressure = load[:, None, :] * indentation[None, :, :]
        return np.asarray(p.counts_per_mm * (pressure @ self.receptive_fields), dtype=np.float64)

    def _around_rim(self, values: FloatArray, angles_deg: FloatArray) -> FloatArray:
        """Periodic linear interpolation of per-collection-angle values at any angle."""
        step = self.params.angle_step_deg
        position = (angles_deg % 360.0) / step
        low = np.floor(position).astype(np.int64) % values.size
        frac = position - np.floor(position)
        return np.asarray(values[low] * (1.0 - frac) + values[(low + 1) % values.size] * frac)

    def depth_profiles(self, depths_mm: FloatArray, contact_times_s: FloatArray) -> FloatArray:
        """Indentation against time for taps of given hold depths and contact times: (n, n_samples)."""
        p = self.params
        t = self.sample_times_s[None, :] - contact_times_s[:, None]
        rise = np.clip(t / p.press_time_s, 0.0, 1.0)
        fall = np.clip((t - p.press_time_s - p.hold_time_s) / p.release_time_s, 0.0, 1.0)
        # Smooth-step ramps: the motor accelerates and decelerates rather than jerking.
        shape = _smoothstep(rise) * (1.0 - _smoothstep(fall))
        return np.asarray(depths_mm[:, None] * shape, dtype=np.float64)

    def render(
        self,
        static: FloatArray,
        depths_mm: FloatArray,
        contact_times_s: FloatArray,
        session: SessionCondition,
        noise: FloatArray,
    ) -> npt.NDArray[np.uint8]:
        """Turn static responses (n, L, K) and the tap's random draws into uint8 taps (n, K, S)."""
        p = self.params
        depth = np.clip(self.depth_profiles(depths_mm, contact_times_s), 0.0, self.depth_levels[-1])
        level = depth / (self.depth_levels[1] - self.depth_levels[0])
        low = np.minimum(level.astype(np.int64), self.depth_levels.size - 2)
        frac = (level - low)[:, :, None]
        rows = np.arange(static.shape[0])[:, None]
        response = static[rows, low] * (1.0 - frac) + static[rows, low + 1] * frac  # (n, S, K)
        # Stress relaxation while strained, counted from contact.
        held = np.clip(self.sample_times_s[None, :] - contact_times_s[:, None], 0.0, None)
        relax = 1.0 - p.relaxation_fraction * (1.0 - np.exp(-held / p.relaxation_time_s))
        response = response * relax[:, :, None]
        # Foam lag: first-order low-pass along time, exact for a sampled first-order system.
        alpha = 1.0 - np.exp(-1.0 / (p.sample_rate_hz * p.foam_lag_s))
        lagged = np.empty_like(response)
        state = np.zeros_like(response[:, 0, :])
        for sample in range(response.shape[1]):
            state += alpha * (response[:, sample, :] - state)
            lagged[:, sample, :] = state
        drift = np.asarray(session.sensitivity_drift or (1.0,) * p.n_taxels, dtype=np.float64)
        gain = self.taxel_sensitivity * self.normal_coupling * drift
        counts = p.saturation_counts * np.tanh(lagged * gain / p.saturation_counts)
        counts = counts.transpose(0, 2, 1) + p.noise_counts * noise
        return np.clip(np.rint(counts), 0, 255).astype(np.uint8)

    # --- stochastic taps ------------------------------------------------------------------------------------
    def taps(
        self,
        angles_deg: npt.ArrayLike,
        offsets_mm: npt.ArrayLike,
        rng: np.random.Generator,
        session: SessionCondition | None = None,
    ) -> npt.NDArray[np.uint8]:
        """Taps at the poses given by broadcasting ``angles_deg`` and ``offsets_mm``: (n, K, S) uint8.

        Draws, in order: every tap's depth jitter (n normals), every tap's timing jitter (n normals),
        the noise (n x K x S normals).
        """
        p = self.params
        session = session if session is not None else SessionCondition()
        static = self.static_response(angles_deg, offsets_mm, session)
        n = static.shape[0]
        depths = np.asarray(
            p.press_depth_mm + session.depth_bias_mm + p.depth_jitter_mm * rng.standard_normal(n),
            dtype=np.float64,
        )
        contact = np.asarray(p.contact_time_s + p.timing_jitter_s * rng.standard_normal(n), dtype=np.float64)
        noise = rng.standard_normal((n, p.n_taxels, p.n_samples))
        return self.render(static, np.maximum(depths, 0.0), contact, session, noise)

    def tap(
        self,
        angle_deg: float,
        offset_mm: float,
        rng: np.random.Generator,
        session: SessionCondition | None = None,
    ) -> npt.NDArray[np.uint8]:
        """One tap (n_taxels, n_samples) at an exact pose; draws as :meth:`taps` with n = 1."""
        return self.taps([angle_deg], [offset_mm], rng, session)[0]

    def collect(self, rng: np.random.Generator, session: SessionCondition, label: str) -> TactileDataset:
        """Run the thesis's collection protocol (section 3.3) in one session.

        Every angle row is collected with one :meth:`taps` call, rows in increasing angle.
        """
        p = self.params
        angles = p.angles_deg
        offsets = p.offsets_mm
        rows = [self.taps(angle, offsets, rng, session) for angle in angles]
        meta = {
            "sensor": "synthetic iCub fingertip (perception.sensor)",
            "session": label,
            "edge_offset_mm": p.resolved_edge_offset_mm,
            "session_condition": asdict(session),
            "sensor_params": p.to_dict(),
        }
        return TactileDataset(
            taps=np.stack(rows),
            angles_deg=angles,
            offsets_mm=offsets,
            taps_per_position=p.taps_per_position,
            sample_rate_hz=p.sample_rate_hz,
            meta=json.loads(json.dumps(meta)),
        )


def _smoothstep(x: FloatArray) -> FloatArray:
    return np.asarray(x * x * (3.0 - 2.0 * x), dtype=np.float64)


def synthesize_pair(
    params: SensorParams | None = None, *, seed: int = 0
) -> tuple[TactileDataset, TactileDataset]:
    """A training and a test session of one synthetic sensor, deterministic in ``seed``.

    ``SeedSequence(seed)`` is split into three streams: the sensor (its sensitivities), then the training
    session (its conditions, then its taps), then the test session.
    """
    params = params if params is not None else SensorParams()
    sensor_seq, train_seq, test_seq = np.random.SeedSequence(seed).spawn(3)
    sensor = FingertipSensor(params, rng=np.random.default_rng(sensor_seq))
    pair = []
    for label, sequence in (("train", train_seq), ("test", test_seq)):
        rng = np.random.default_rng(sequence)
        session = sensor.draw_session(rng)
        dataset = sensor.collect(rng, session, label)
        dataset.meta["seed"] = seed
        pair.append(dataset)
    return pair[0], pair[1]
