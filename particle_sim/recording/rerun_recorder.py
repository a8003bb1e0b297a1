"""Rerun recording (``.rrd`` file, or a live stream to a viewer) of a run, and conversion of a
run's MCAP bag into one.

Entities (chamber frame, metres; timeline ``sim_time``, a duration in seconds):

- ``chamber``: static wireframe (LineStrips3D): rings at z = 0, L and between, axial lines.
- ``legend/diameter``: static colour scale beside the chamber (swatches 1-100 um, labelled).
- ``world/particles``: Points3D of the live particles, with a ``particle_id`` component.
- ``world/trails``: LineStrips3D, recent positions of (some) particles.
- ``world/wall_impacts``: Points3D, every wall impact so far.
- ``world/hot_spots``: Points3D, the hot-spot map (engine.hot_spots): the wall bins hit so far
  on the chamber surface, coloured by impact energy per area (log scale over the map's range).
- ``stats/live``, ``stats/impacts``, ``stats/confinement``: Scalars.

Point size: a particle's physical radius (0.5-50 um) would be invisible in a 0.1 m chamber, so
points are drawn with a display radius in UI points that grows with log10(diameter), from 1.5 pt
at 1 um to 4 pt at 100 um. Colour: diameter on a log10 viridis map fixed from 1 um (dark) to
100 um (yellow), so a colour means the same size in every frame and every run; or, with
``colour_by='id'``, a fixed colour per particle id.

Blueprint (what the viewer opens on): the 3D view framing the whole chamber from outside, its
axis upright, the colour scale beside it and the three series to the right. The viewer opens a
file at its last frame (``make run`` ends with particles in the chamber); clicking the
live-particles plot moves the time cursor there. (Rerun 0.41's blueprint cannot set the time
cursor; a second blueprint sent at the end, e.g. to select the busiest window, makes the viewer
open at the start of the recording instead, where the chamber is still empty.)

Destination: a path writes a file; a ``rerun+http://HOST:PORT/proxy`` URL streams to a running
viewer or ``rerun --serve-grpc`` server (watch live); ``serve_web`` serves the web viewer.
"""

from __future__ import annotations

import json
import os
import urllib.parse
import uuid
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .mcap_reader import decode, iter_messages, read_metadata
from .mcap_writer import RecordingError

__all__ = ["RerunRecorder", "cloud_to_array", "diameter_colours", "is_viewer_url", "mcap_to_rrd",
           "web_viewer_url"]

D_RANGE = (1e-6, 1e-4)  # m, ends of the colour and size scales
_UI_RADIUS = (1.5, 4.0)  # UI points at the ends of D_RANGE
_VIRIDIS = np.array(
    [
        (68, 1, 84), (71, 44, 122), (59, 81, 139), (44, 113, 142), (33, 144, 141),
        (39, 173, 129), (92, 200, 99), (170, 220, 50), (253, 231, 37),
    ],
    dtype=float,
)  # fmt: skip
_INFERNO = np.array(
    [(0, 0, 4), (40, 11, 84), (101, 21, 110), (159, 42, 99), (212, 72, 66), (245, 125, 21),
     (250, 193, 39), (252, 255, 164)],
    dtype=float,
)  # fmt: skip
_CHAMBER_COLOUR = (160, 160, 170)
_TRAIL_COLOUR = (170, 175, 230, 90)  # faint: trails show paths without hiding the particles
_LEGEND_DIAMETERS = (1e-6, 3e-6, 1e-5, 3e-5, 1e-4)  # m
_LABEL_COLOUR = (128, 128, 140)  # mid grey: readable on the dark native and light web themes
MAX_TRAILS = 100  # trails recorded (the node's and mcap_to_rrd's): 1.2 MB/s of .rrd at 10 Hz
URL_SCHEMES = ("rerun+http", "rerun+https", "rerun")
_KINDS = {"bv": "bidirectional vortex chamber", "srm": "solid rocket motor chamber"}


def _log_scale(diameters: np.ndarray) -> np.ndarray:
    """Diameter (m) -> 0..1 on the fixed log10 scale D_RANGE."""
    lo, hi = np.log10(D_RANGE)
    d = np.clip(np.asarray(diameters, dtype=float), *D_RANGE)
    return (np.log10(d) - lo) / (hi - lo)


def _palette(fraction: np.ndarray, table: np.ndarray) -> np.ndarray:
    """RGB (N, 3) uint8 interpolated in `table` (K, 3) at fractions 0..1."""
    s = np.asarray(fraction, dtype=float) * (len(table) - 1)
    i = np.minimum(s.astype(int), len(table) - 2)
    f = (s - i)[:, None]
    return ((1 - f) * table[i] + f * table[i + 1]).round().astype(np.uint8)


def diameter_colours(diameters: np.ndarray) -> np.ndarray:
    """RGB (N, 3) uint8 for diameters (m): viridis on log10 D over D_RANGE (1-100 um)."""
    return _palette(_log_scale(diameters), _VIRIDIS)


def heat_colours(values: np.ndarray) -> np.ndarray:
    """RGB (N, 3) uint8 for positive values: inferno on log10 over their own range."""
    logs = np.log10(np.asarray(values, dtype=float))
    if len(logs) == 0:
        return np.zeros((0, 3), np.uint8)
    span = logs.max() - logs.min()
    return _palette((logs - logs.min()) / span if span > 0 else np.ones(len(logs)), _INFERNO)


def _id_colours(ids: np.ndarray) -> np.ndarray:
    """A fixed pseudo-random RGB (N, 3) uint8 per particle id."""
    h = (np.asarray(ids, dtype=np.uint64) * np.uint64(2654435761)) & np.uint64(0xFFFFFF)
    rgb = np.stack([(h >> np.uint64(s)) & np.uint64(0xFF) for s in (16, 8, 0)], axis=1)
    return (64 + rgb.astype(np.uint16) * 3 // 4).astype(np.uint8)


def _display_radii(diameters: np.ndarray) -> np.ndarray:
    lo, hi = _UI_RADIUS
    return rr.Radius.ui_points(lo + (hi - lo) * _log_scale(diameters))


def web_viewer_url(port: int) -> str:
    """The page of the web viewer served on `port` (RerunRecorder's serve_web), connected to
    its stream."""
    stream = urllib.parse.quote(f"rerun+http://127.0.0.1:{port + 1}/proxy", safe="")
    return f"http://localhost:{port}/?url={stream}"


def is_viewer_url(destination: str) -> bool:
    """Whether a record.rrd value names a viewer to stream to (rerun+http://HOST:PORT/proxy)."""
    return urllib.parse.urlsplit(destination).scheme in URL_SCHEMES


def _legend(stream: rr.RecordingStream, radius: float, length: float) -> None:
    """The diameter colour scale: swatches in a column beside the chamber, labelled by a second
    entity in mid grey (a label takes its point's colour, and dark viridis is unreadable)."""
    d = np.array(_LEGEND_DIAMETERS)
    z = np.linspace(0.15, 0.55, len(d)) * length
    x = max(1.9 * radius, 0.25 * length)  # clear of a slender chamber (SRM: L = 20 a) too
    at = np.column_stack([np.full(len(d), x), np.zeros(len(d)), z])
    stream.log("legend/diameter", rr.Points3D(at, colors=diameter_colours(d),
                                              radii=rr.Radius.ui_points(6.0)), static=True)
    labels = [f"{1e6 * x:g} um" for x in d] + ["diameter"]
    at = np.vstack([at + [0.24 * x, 0.0, 0.0], [1.1 * x, 0.0, 0.66 * length]])
    stream.log("legend/labels", rr.Points3D(at, colors=_LABEL_COLOUR,
                                            radii=rr.Radius.ui_points(0.1), labels=labels,
                                            show_labels=True), static=True)


def _chamber_strips(radius: float, length: float, rings: int = 4, lines: int = 8) -> list:
    theta = np.linspace(0.0, 2 * np.pi, 73)
    circle = np.stack([radius * np.cos(theta), radius * np.sin(theta)], axis=1)
    strips = [
        np.column_stack([circle, np.full(len(theta), z)])
        for z in np.linspace(0, length, rings + 1)
    ]
    for phi in np.linspace(0.0, 2 * np.pi, lines, endpoint=False):
        x, y = radius * np.cos(phi), radius * np.sin(phi)
        strips.append(np.array([[x, y, 0.0], [x, y, length]]))
    strips.append(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, length]]))  # axis
    return strips


class RerunRecorder:
    """Writes one ``.rrd`` file through its own RecordingStream (never the global one).

    ``chamber_radius`` and ``chamber_length`` in m; ``kind`` is ``'bv'`` or ``'srm'``. Every
    ``log_*`` call takes the simulation time ``t`` (s) and stamps its data with it on the
    ``sim_time`` timeline of this recorder's stream. Calls after :meth:`close` are ignored.

    ``path`` is a file path, a viewer URL (:func:`is_viewer_url`) or empty; ``serve_web`` (a
    port, 0 = off) also serves Rerun's web viewer on http://localhost:PORT, fed by a gRPC server
    on PORT + 1. The stream binds 127.0.0.1 only (forward PORT + 1 to watch from another
    machine); Rerun's page server has no bind option and listens on every interface, but it
    serves only the viewer's code, not data.
    """

    max_trails = MAX_TRAILS  # trails worth logging per call (a caller may pass fewer)

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chamber_radius: float,
        chamber_length: float,
        kind: str,
        recording_id: str | None = None,
        serve_web: int = 0,
    ) -> None:
        if kind not in _KINDS:
            raise ValueError(f"kind must be one of {sorted(_KINDS)}: {kind!r}")
        self.path = os.fspath(path)
        self._stream = rr.RecordingStream(
            application_id="particle_sim", recording_id=recording_id or str(uuid.uuid4())
        )
        is_file = bool(self.path) and not is_viewer_url(self.path)
        sinks: list[Any] = []
        if is_file:
            sinks.append(rr.FileSink(self.path))
        elif self.path:
            sinks.append(rr.GrpcSink(self.path))
        if serve_web:
            sinks.append(rr.GrpcServerSink(bind_ip="127.0.0.1", port=serve_web + 1))
        if not sinks:
            raise ValueError("RerunRecorder: neither a path nor serve_web given")
        live = bool(serve_web) or not is_file  # a viewer watches: follow the newest data
        blueprint = _blueprint(kind, chamber_radius, chamber_length, live=live)
        try:
            self._stream.set_sinks(*sinks, default_blueprint=blueprint)
            if serve_web:
                rr.serve_web_viewer(web_port=serve_web, open_browser=False)
        except (RuntimeError, ValueError, OSError) as exc:
            raise RecordingError(self.path or f"web viewer :{serve_web}", str(exc)) from exc
        self._closed = False
        self._impact_positions = np.empty((0, 3), dtype=np.float32)
        self._impact_diameters = np.empty(0, dtype=np.float32)
        self._stream.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._stream.log(
            "chamber",
            rr.LineStrips3D(
                _chamber_strips(chamber_radius, chamber_length),
                radii=rr.Radius.ui_points(0.75),
                colors=_CHAMBER_COLOUR,
                labels=_KINDS[kind],
                show_labels=False,
            ),
            static=True,
        )
        _legend(self._stream, chamber_radius, chamber_length)

    def _at(self, t: float) -> bool:
        """Set ``sim_time`` = t (s) on this stream; False once closed."""
        if self._closed:
            return False
        self._stream.set_time("sim_time", duration=float(t))
        return True

    def log_particles(
        self,
        t: float,
        positions: np.ndarray,
        diameters: np.ndarray,
        ids: np.ndarray,
        colour_by: str = "diameter",
    ) -> None:
        """Live particles at time t (s): positions (N, 3) m, diameters (N,) m, ids (N,) uint32.

        ``colour_by`` is ``'diameter'`` (log colour map, fixed scale) or ``'id'``.
        """
        if colour_by not in ("diameter", "id"):
            raise ValueError(f"colour_by must be 'diameter' or 'id': {colour_by!r}")
        if not self._at(t):
            return
        colours = diameter_colours(diameters) if colour_by == "diameter" else _id_colours(ids)
        points = rr.Points3D(positions, radii=_display_radii(diameters), colors=colours)
        if len(ids) == 0:  # an empty chamber: AnyValues refuses an empty batch
            self._stream.log("world/particles", points)
            return
        self._stream.log("world/particles", points,
                         rr.AnyValues(particle_id=np.asarray(ids, dtype=np.uint32)))

    def log_trails(self, t: float, strips: Sequence[np.ndarray]) -> None:
        """Trails at time t (s): one (K, 3) array of positions (m) per particle."""
        if self._at(t):
            self._stream.log(
                "world/trails",
                rr.LineStrips3D(list(strips), radii=rr.Radius.ui_points(0.5),
                                colors=_TRAIL_COLOUR),
            )

    def log_impacts(self, t: float, positions: np.ndarray, diameters: np.ndarray) -> None:
        """New wall impacts at time t (s): positions (M, 3) m, diameters (M,) m.

        The entity shows every impact logged so far (it accumulates).
        """
        if not self._at(t):
            return
        self._impact_positions = np.concatenate(
            [self._impact_positions, np.asarray(positions, dtype=np.float32).reshape(-1, 3)]
        )
        self._impact_diameters = np.concatenate(
            [self._impact_diameters, np.asarray(diameters, dtype=np.float32).ravel()]
        )
        self._stream.log(
            "world/wall_impacts",
            rr.Points3D(
                self._impact_positions,
                radii=rr.Radius.ui_points(3.0),
                colors=diameter_colours(self._impact_diameters),
            ),
        )

    def log_hot_spots(self, t: float, points: np.ndarray, energy_per_area: np.ndarray) -> None:
        """The hot-spot map at time t (s): the wall bins hit so far, as points (M, 3) m on
        the chamber surface coloured by their impact energy per area (J/m^2, log scale)."""
        if len(points) and self._at(t):  # (AnyValues refuses an empty batch)
            self._stream.log(
                "world/hot_spots",
                rr.Points3D(np.asarray(points, dtype=np.float32).reshape(-1, 3),
                            radii=rr.Radius.ui_points(5.0), colors=heat_colours(energy_per_area)),
                rr.AnyValues(energy_per_area=np.asarray(energy_per_area, dtype=float)),
            )

    def log_scalars(self, t: float, live: int, impacts: int, confinement_fraction: float) -> None:
        """Time-series values at time t (s): live count, cumulative wall impacts, and the
        confinement fraction (share of particles so far that have not hit the wall, 0..1)."""
        if not self._at(t):
            return
        self._stream.log("stats/live", rr.Scalars(float(live)))
        self._stream.log("stats/impacts", rr.Scalars(float(impacts)))
        self._stream.log("stats/confinement", rr.Scalars(float(confinement_fraction)))

    def log_scalar_series(
        self,
        t: np.ndarray,
        live: np.ndarray,
        impacts: np.ndarray,
        confinement_fraction: np.ndarray,
    ) -> None:
        """Many rows of :meth:`log_scalars` at once (columns of equal length; t in s)."""
        if self._closed:
            return
        times = [rr.TimeColumn("sim_time", duration=np.asarray(t, dtype=float))]
        for name, values in (
            ("live", live),
            ("impacts", impacts),
            ("confinement", confinement_fraction),
        ):
            self._stream.send_columns(
                f"stats/{name}",
                indexes=times,
                columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)),
            )

    def close(self) -> None:
        """Flush everything and disconnect. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stream.flush()
        self._stream.disconnect()

    def __enter__(self) -> RerunRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _blueprint(kind: str, radius: float, length: float, *, live: bool = False) -> rrb.Blueprint:
    """The layout (module docstring). The eye looks at the chamber's middle from outside, far
    enough back (1.45 L, slightly above) for the whole length and the legend to fit; ``live``
    follows the newest data."""
    distance = 1.45 * max(length, 4 * radius)
    eye = rrb.EyeControls3D(position=(0.8 * distance, -0.6 * distance, 0.7 * length),
                            look_target=(0.0, 0.0, 0.45 * length), eye_up=(0.0, 0.0, 1.0))
    time_panel = rrb.TimePanel(timeline="sim_time", state="collapsed",
                               play_state="following" if live else None)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                name=_KINDS[kind], origin="/",
                contents=["/world/**", "/chamber/**", "/legend/**"], eye_controls=eye,
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="live particles", origin="/stats/live"),
                rrb.TimeSeriesView(name="wall impacts", origin="/stats/impacts"),
                rrb.TimeSeriesView(name="confinement fraction", origin="/stats/confinement"),
            ),
            column_shares=[3, 1],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        time_panel,
    )


_POINTFIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def cloud_to_array(msg: Any) -> np.ndarray:
    """Structured numpy view (one record per point) of a sensor_msgs/PointCloud2."""
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype(
        {
            "names": [f.name for f in msg.fields],
            "formats": [
                (order + _POINTFIELD_DTYPES[f.datatype], (f.count,))
                if f.count > 1
                else order + _POINTFIELD_DTYPES[f.datatype]
                for f in msg.fields
            ],
            "offsets": [f.offset for f in msg.fields],
            "itemsize": msg.point_step,
        }
    )
    return np.frombuffer(msg.data, dtype=dtype, count=msg.width * msg.height)


def _chamber_from_metadata(mcap_path: str | os.PathLike[str]) -> tuple[float, float, str]:
    params = read_metadata(mcap_path).get("particle_sim.parameters", {})
    try:
        radius = float(params["chamber_radius"])
        return radius, radius * float(params["length_ratio"]), params["chamber"]
    except (KeyError, ValueError) as exc:
        raise ValueError(
            f"{os.fspath(mcap_path)}: chamber size not given and not in the "
            f"'particle_sim.parameters' metadata ({exc})"
        ) from exc


class _Trails:
    """Recent positions of up to ``count`` particles, keyed by id."""

    def __init__(self, length: int, count: int) -> None:
        self.length = length
        self.count = count
        self.history: dict[int, deque] = {}

    def update(self, ids: np.ndarray, positions: np.ndarray) -> list[np.ndarray]:
        order = np.argsort(ids, kind="stable")
        sorted_ids = ids[order]
        tracked = np.fromiter(self.history, dtype=ids.dtype, count=len(self.history))
        where = np.searchsorted(sorted_ids, tracked)
        alive = where < len(sorted_ids)
        alive[alive] = sorted_ids[where[alive]] == tracked[alive]
        for pid in tracked[~alive]:
            del self.history[int(pid)]
        need = self.count - len(self.history)
        if need > 0:
            fresh = sorted_ids[~np.isin(sorted_ids, tracked[alive])][:need]
            self.history.update((int(pid), deque(maxlen=self.length)) for pid in fresh)
        keys = np.fromiter(self.history, dtype=ids.dtype, count=len(self.history))
        rows = order[np.searchsorted(sorted_ids, keys)]
        for pid, row in zip(keys, rows, strict=True):
            self.history[int(pid)].append(positions[row])
        return [np.array(h) for h in self.history.values() if len(h) > 1]


def mcap_to_rrd(
    mcap_path: str | os.PathLike[str],
    rrd_path: str | os.PathLike[str],
    *,
    chamber_radius: float | None = None,
    chamber_length: float | None = None,
    kind: str | None = None,
    particles_topic: str = "/particle_sim/particles",
    events_topic: str = "/particle_sim/events",
    trail_length: int = 50,
    max_trails: int = MAX_TRAILS,
) -> int:
    """Convert a run's MCAP bag into our Rerun view; returns the number of particle frames.

    Reads ``particles_topic`` (PointCloud2 with x, y, z, diameter, id; ``sim_time`` = header
    stamp) and ``events_topic`` (std_msgs/String JSON; ``wall_impact`` events with t, x, y, z,
    diameter). Chamber radius and length (m) and kind default to the bag's
    ``particle_sim.parameters`` metadata (``chamber_radius``, ``length_ratio``, ``chamber``).
    Truncated bags are converted up to their last complete chunk.
    """
    if chamber_radius is None or chamber_length is None or kind is None:
        meta_radius, meta_length, meta_kind = _chamber_from_metadata(mcap_path)
        chamber_radius = meta_radius if chamber_radius is None else chamber_radius
        chamber_length = meta_length if chamber_length is None else chamber_length
        kind = meta_kind if kind is None else kind
    trails = _Trails(trail_length, max_trails)
    seen_ids = np.empty(0, dtype=np.uint32)
    rows: list[tuple[float, int, int, float]] = []
    impacts = 0
    t = 0.0
    with RerunRecorder(
        rrd_path, chamber_radius=chamber_radius, chamber_length=chamber_length, kind=kind
    ) as rec:
        for topic, type_name, _, data in iter_messages(mcap_path, [particles_topic, events_topic]):
            if topic == particles_topic:
                msg = decode(type_name, data)
                t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
                cloud = cloud_to_array(msg)
                positions = np.column_stack([cloud["x"], cloud["y"], cloud["z"]])
                ids = cloud["id"].astype(np.uint32)
                rec.log_particles(t, positions, cloud["diameter"], ids)
                rec.log_trails(t, trails.update(ids, positions))
                seen_ids = np.union1d(seen_ids, ids)
                rows.append((t, len(ids), impacts, 1.0 - impacts / max(len(seen_ids), 1)))
            else:
                event = json.loads(decode(type_name, data).data)
                if event.get("type") == "wall_impact":
                    impacts += 1
                    if "id" in event:
                        seen_ids = np.union1d(seen_ids, [event["id"]]).astype(np.uint32)
                    rec.log_impacts(
                        float(event.get("t", t)),
                        np.array([[event["x"], event["y"], event["z"]]]),
                        np.array([event.get("diameter", D_RANGE[0])]),
                    )
        if rows:
            rec.log_scalar_series(*np.array(rows).T)
    return len(rows)
