"""Rerun recording (``.rrd`` file, or a live stream to a viewer) of a run, and conversion of a
run's MCAP bag into one.

Entities (chamber frame, metres; timeline ``sim_time``, a duration in seconds):

- ``chamber``: static wireframe (LineStrips3D): rings at z = 0, L and between, axial lines.
- ``legend/diameter``: static colour scale beside the chamber (swatches 1-100 um, labelled).
- ``world/particles``: Points3D of the live particles, with a ``particle_id`` component.
- ``world/trails``: LineStrips3D, recent positions of (some) particles.
- ``world/wall_impacts``: Points3D, every wall impact so far (the thesis's "hot spots"),
  coloured by diameter; ``world/headwall``: every headwall contact so far, in one colour
  (orange) so that they stand apart from the wall impacts at the headwall corner.
- ``stats/live``, ``stats/impacts``, ``stats/headwall``: Scalars (counts);
  ``stats/confinement``: the confinement fraction (``engine.confinement``: exits among the
  particles whose fate is known), not logged while no fate is known.
- ``world/hot_spots``: Points3D, the hot-spot map (engine.hot_spots): the wall bins hit so far
  on the chamber surface, coloured by impact energy per area (log scale over the map's range).

Point size: a particle's physical radius (0.5-50 um) would be invisible in a 0.1 m chamber, so
points are drawn with a display radius in UI points that grows with log10(diameter), from 1.5 pt
at 1 um to 4 pt at 100 um. Colour: diameter on the fixed log10 viridis map of ``display`` (1 um
dark to 100 um yellow, as the RViz markers); or, with ``colour_by='id'``, a fixed colour per
particle id.

Blueprint (what the viewer opens on): the 3D view framing the whole chamber from outside, its
axis upright, the colour scale beside it and the series to the right (live count; wall impacts
and headwall contacts; confinement). A file is closed with a second blueprint that selects the
window in which particles were in the chamber (``time_selection``, the first to the last frame
with a live particle) and plays it in a loop (``loop_mode='selection'``), with the count axes
from 0 to their largest value and the confinement axis 0..1, so a recording of any length
opens on particles, not on the empty chamber at its start or end.

Destination: a path writes a file; a ``rerun+http://HOST:PORT/proxy`` URL streams to a running
viewer or ``rerun --serve-grpc`` server (watch live); ``serve_web`` serves the web viewer.
"""

from __future__ import annotations

import json
import math
import os
import urllib.parse
import uuid
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..engine.confinement import FateTally, confinement_fraction
from .display import (
    D_RANGE,
    Trails,
    chamber_polylines,
    diameter_colours,
    heat_colours,
    log_scale,
)
from .mcap_reader import decode, iter_messages, read_metadata
from .mcap_writer import RecordingError
from .point_cloud import cloud_to_arrays

__all__ = ["CONTACTS", "RerunRecorder", "is_viewer_url", "mcap_to_rrd", "web_viewer_url"]

_UI_RADIUS = (1.5, 4.0)  # UI points at the ends of D_RANGE
_HEADWALL_COLOUR = (255, 140, 30)  # orange: apart from viridis, so from the wall impacts
# A file gathers rows into chunks of up to 2 s of wall time or 2 MiB: the node logs a frame every
# tick, and the default flush (every 0.2 s) made ~1 100 chunks of a 40 s demo, which the viewer
# was still indexing when it drew its first frames (an empty chamber; compacted, the same data
# showed). Larger chunks (16 MiB) made a converted bag load as slowly.
FILE_BATCHING = rr.ChunkBatcherConfig(flush_tick=2.0, flush_num_bytes=2 << 20)
# The series: entity under stats/, legend name, line colour
_SERIES = (("live", "live", (90, 200, 160)), ("impacts", "wall impacts", (120, 160, 255)),
           ("headwall", "headwall contacts", _HEADWALL_COLOUR),
           ("confinement", "confinement", (230, 230, 120)))
# Contact events drawn where they happened: event type -> entity under world/.
CONTACTS = {"wall_impact": "wall_impacts", "headwall": "headwall"}
_CHAMBER_COLOUR = (160, 160, 170)
_TRAIL_COLOUR = (170, 175, 230, 90)  # faint: trails show paths without hiding the particles
_LEGEND_DIAMETERS = (1e-6, 3e-6, 1e-5, 3e-5, 1e-4)  # m
_LABEL_COLOUR = (128, 128, 140)  # mid grey: readable on the dark native and light web themes
RECORDED_TRAILS = 100  # trails recorded (node, run, mcap_to_rrd): ~1.2 MB of .rrd per 10 frames
URL_SCHEMES = ("rerun+http", "rerun+https", "rerun")
_KINDS = {"bv": "bidirectional vortex chamber", "srm": "solid rocket motor chamber"}


def _id_colours(ids: np.ndarray) -> np.ndarray:
    """A fixed pseudo-random RGB (N, 3) uint8 per particle id."""
    h = (np.asarray(ids, dtype=np.uint64) * np.uint64(2654435761)) & np.uint64(0xFFFFFF)
    rgb = np.stack([(h >> np.uint64(s)) & np.uint64(0xFF) for s in (16, 8, 0)], axis=1)
    return (64 + rgb.astype(np.uint16) * 3 // 4).astype(np.uint8)


def _display_radii(diameters: np.ndarray) -> np.ndarray:
    lo, hi = _UI_RADIUS
    return rr.Radius.ui_points(lo + (hi - lo) * log_scale(diameters))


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

    max_trails = RECORDED_TRAILS  # trails worth logging per call (a caller may pass fewer)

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
        is_file = bool(self.path) and not is_viewer_url(self.path)
        live = bool(serve_web) or not is_file  # a viewer watches: follow the newest data
        self._stream = rr.RecordingStream(
            application_id="particle_sim", recording_id=recording_id or str(uuid.uuid4()),
            batcher_config=None if live else FILE_BATCHING,
        )
        sinks: list[Any] = []
        if is_file:
            sinks.append(rr.FileSink(self.path))
        elif self.path:
            sinks.append(rr.GrpcSink(self.path))
        if serve_web:
            sinks.append(rr.GrpcServerSink(bind_ip="127.0.0.1", port=serve_web + 1))
        if not sinks:
            raise ValueError("RerunRecorder: neither a path nor serve_web given")
        blueprint = _blueprint(kind, chamber_radius, chamber_length, live=live)
        try:
            self._stream.set_sinks(*sinks, default_blueprint=blueprint)
            if serve_web:
                rr.serve_web_viewer(web_port=serve_web, open_browser=False)
        except (RuntimeError, ValueError, OSError) as exc:
            raise RecordingError(self.path or f"web viewer :{serve_web}", str(exc)) from exc
        self._closed = False
        self._live = live
        self._radius, self._length, self._kind = chamber_radius, chamber_length, kind
        self._contacts = {kind: (np.empty((0, 3), np.float32), np.empty(0, np.float32))
                          for kind in CONTACTS}
        self._busy: list[float] = []  # first and last sim_time with a live particle, s
        self._largest = {"live": 0.0, "contacts": 0.0}  # for the final axis ranges
        self._stream.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._stream.log(
            "chamber",
            rr.LineStrips3D(
                chamber_polylines(chamber_radius, chamber_length),
                radii=rr.Radius.ui_points(0.75),
                colors=_CHAMBER_COLOUR,
                labels=_KINDS[kind],
                show_labels=False,
            ),
            static=True,
        )
        _legend(self._stream, chamber_radius, chamber_length)
        for name, label, colour in _SERIES:
            self._stream.log(f"stats/{name}", rr.SeriesLines(colors=colour, names=label),
                             static=True)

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
        if len(ids):
            self._busy[1:] = [float(t)]
            if len(self._busy) == 1:
                self._busy.insert(0, float(t))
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

    def log_contacts(self, t: float, kind: str, positions: np.ndarray,
                     diameters: np.ndarray) -> None:
        """New contacts of ``kind`` (a key of CONTACTS: wall_impact, headwall) at time t (s):
        positions (M, 3) m, diameters (M,) m. The entity shows every contact so far."""
        if not self._at(t):
            return
        old_positions, old_diameters = self._contacts[kind]
        positions = np.concatenate(
            [old_positions, np.asarray(positions, dtype=np.float32).reshape(-1, 3)])
        diameters = np.concatenate(
            [old_diameters, np.asarray(diameters, dtype=np.float32).ravel()])
        self._contacts[kind] = positions, diameters
        colours = diameter_colours(diameters) if kind == "wall_impact" else _HEADWALL_COLOUR
        self._stream.log(f"world/{CONTACTS[kind]}",
                         rr.Points3D(positions, radii=rr.Radius.ui_points(3.0), colors=colours))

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

    def log_scalars(self, t: float, live: int, tally: Mapping[str, int]) -> None:
        """Time-series values at time t (s): the live count and, from ``tally`` (particles by
        event type, as ``engine.confinement.FateTally``), the wall impacts, the headwall
        contacts and the confinement fraction so far (not logged while none is known). Rows
        logged one by one are batched into chunks by the stream."""
        if not self._at(t):
            return
        row = {"live": float(live), "impacts": float(tally.get("wall_impact", 0)),
               "headwall": float(tally.get("headwall", 0)),
               "confinement": confinement_fraction(tally)}
        self._track_largest(row["live"], max(row["impacts"], row["headwall"]))
        for name, value in row.items():
            if not math.isnan(value):
                self._stream.log(f"stats/{name}", rr.Scalars(value))

    def log_scalar_series(self, t: np.ndarray, live: np.ndarray, impacts: np.ndarray,
                          headwall: np.ndarray, confinement_fraction: np.ndarray) -> None:
        """Many rows of :meth:`log_scalars` at once (columns of equal length; t in s; NaN
        confinement where no fate is known yet)."""
        if self._closed:
            return
        t, live, impacts, headwall, confinement = (
            np.asarray(c, dtype=float) for c in (t, live, impacts, headwall,
                                                 confinement_fraction))
        self._track_largest(float(live.max(initial=0.0)),
                            float(max(impacts.max(initial=0.0), headwall.max(initial=0.0))))
        known = ~np.isnan(confinement)
        for name, times, values in (("live", t, live), ("impacts", t, impacts),
                                    ("headwall", t, headwall),
                                    ("confinement", t[known], confinement[known])):
            if len(times):
                self._stream.send_columns(
                    f"stats/{name}", indexes=[rr.TimeColumn("sim_time", duration=times)],
                    columns=rr.Scalars.columns(scalars=values))

    def _track_largest(self, live: float, contacts: float) -> None:
        self._largest["live"] = max(self._largest["live"], live)
        self._largest["contacts"] = max(self._largest["contacts"], contacts)

    def close(self) -> None:
        """Flush everything and disconnect. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if not self._live and len(self._busy) == 2:
            self._stream.send_blueprint(_blueprint(
                self._kind, self._radius, self._length, busy=(self._busy[0], self._busy[1]),
                largest=self._largest))
        self._stream.flush()
        self._stream.disconnect()

    def __enter__(self) -> RerunRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _blueprint(kind: str, radius: float, length: float, *, live: bool = False,
               busy: tuple[float, float] | None = None,
               largest: Mapping[str, float] | None = None) -> rrb.Blueprint:
    """The layout (module docstring). The eye looks at the chamber's middle from outside, far
    enough back (1.45 L, slightly above) for the whole length and the legend to fit; ``live``
    follows the newest data; ``busy`` (s, s) is the window to select and loop over,
    ``largest`` the largest ``live`` and ``contacts`` count, for the axis ranges."""
    distance = 1.45 * max(length, 4 * radius)
    eye = rrb.EyeControls3D(position=(0.8 * distance, -0.6 * distance, 0.7 * length),
                            look_target=(0.0, 0.0, 0.45 * length), eye_up=(0.0, 0.0, 1.0))
    window: dict[str, Any] = {}
    if busy is not None:
        window = {"time_selection": rr.encodings.AbsoluteTimeRange(
                      min=rr.encodings.TimeInt(seconds=busy[0]),
                      max=rr.encodings.TimeInt(seconds=busy[1])),
                  "loop_mode": "selection", "play_state": "playing"}
    elif live:
        window = {"play_state": "following"}
    time_panel = rrb.TimePanel(timeline="sim_time", state="collapsed", **window)

    def axis(top: float | None) -> rrb.ScalarAxis | None:
        return None if top is None else rrb.ScalarAxis(range=(0.0, max(1.0, 1.05 * top)))

    big = largest or {}
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                name=_KINDS[kind], origin="/",
                contents=["/world/**", "/chamber/**", "/legend/**"], eye_controls=eye,
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="live particles", origin="/stats/live",
                                   axis_y=axis(big.get("live"))),
                rrb.TimeSeriesView(name="wall impacts and headwall contacts",
                                   contents=["/stats/impacts", "/stats/headwall"],
                                   axis_y=axis(big.get("contacts"))),
                rrb.TimeSeriesView(name="confinement fraction (exits among known fates)",
                                   origin="/stats/confinement",
                                   axis_y=rrb.ScalarAxis(range=(0.0, 1.05))),
            ),
            column_shares=[3, 1],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        time_panel,
    )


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
    max_trails: int = RECORDED_TRAILS,
) -> int:
    """Convert a run's MCAP bag into our Rerun view; returns the number of particle frames.

    Reads ``particles_topic`` (PointCloud2 with x, y, z, diameter, id; ``sim_time`` = header
    stamp) and ``events_topic`` (std_msgs/String JSON: ``injected`` counts, fates with t, x,
    y, z, diameter; the contacts of CONTACTS are drawn). Chamber radius and length (m) and
    kind default to the bag's ``particle_sim.parameters`` metadata (``chamber_radius``,
    ``length_ratio``, ``chamber``). Truncated bags are converted up to their last complete
    chunk.
    """
    if chamber_radius is None or chamber_length is None or kind is None:
        meta_radius, meta_length, meta_kind = _chamber_from_metadata(mcap_path)
        chamber_radius = meta_radius if chamber_radius is None else chamber_radius
        chamber_length = meta_length if chamber_length is None else chamber_length
        kind = meta_kind if kind is None else kind
    trails = Trails(trail_length, max_trails)
    tally = FateTally()
    rows: list[tuple[float, int, int, int, float]] = []
    t = 0.0
    with RerunRecorder(
        rrd_path, chamber_radius=chamber_radius, chamber_length=chamber_length, kind=kind
    ) as rec:
        for topic, type_name, _, data in iter_messages(mcap_path, [particles_topic, events_topic]):
            if topic == particles_topic:
                msg = decode(type_name, data)
                t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
                cloud = cloud_to_arrays(msg)
                positions = np.column_stack([cloud["x"], cloud["y"], cloud["z"]])
                ids = cloud["id"].astype(np.uint32)
                rec.log_particles(t, positions, cloud["diameter"], ids)
                trails.update(ids, positions.T)
                rec.log_trails(t, trails.strips(max_trails))
                rows.append((t, len(ids), tally["wall_impact"], tally["headwall"],
                             confinement_fraction(tally)))
                continue
            event = json.loads(decode(type_name, data).data)
            kind_of = event.get("type")
            tally[kind_of] += event.get("count", 1) if kind_of == "injected" else 1
            if kind_of in CONTACTS:
                rec.log_contacts(float(event.get("t", t)), kind_of,
                                 np.array([[event["x"], event["y"], event["z"]]]),
                                 np.array([event.get("diameter", D_RANGE[0])]))
        if rows:
            rec.log_scalar_series(*np.array(rows).T)
    return len(rows)
