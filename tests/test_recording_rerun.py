"""Rerun recordings: RerunRecorder and mcap_to_rrd, checked with `rerun rrd verify|print`."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from test_recording_mcap import RERUN, write_bag

from particle_sim.recording.display import diameter_colours
from particle_sim.recording.mcap_writer import RecordingError
from particle_sim.recording.rerun_recorder import RerunRecorder, mcap_to_rrd

ENTITIES = (
    "/chamber",
    "/world/particles",
    "/world/trails",
    "/world/wall_impacts",
    "/world/headwall",
    "/stats/live",
    "/stats/impacts",
    "/stats/headwall",
    "/stats/confinement",
)


def rrd_entities(path: Path, verify: bool = True) -> dict[str, str]:
    """`rerun rrd verify` must pass (unless not `verify`: a stream saved by a receiver that was
    stopped has no footer); returns entity -> its chunk lines of `rerun rrd print`."""
    if verify:
        done = subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True,
                              text=True)
        assert done.returncode == 0, done.stdout + done.stderr
    printed = subprocess.run([RERUN, "rrd", "print", str(path)], capture_output=True, text=True)
    assert printed.returncode == 0, printed.stderr
    entities: dict[str, str] = {}
    for line in printed.stdout.splitlines():
        if line.startswith("Chunk(") and " - /" in line:
            entity, _, columns = line.split(" - ", 1)[1].partition(" - ")
            entities[entity] = entities.get(entity, "") + columns
    return entities


def test_recorder_writes_every_entity(tmp_path: Path) -> None:
    path = tmp_path / "run.rrd"
    rng = np.random.default_rng(1)
    with RerunRecorder(path, chamber_radius=0.1, chamber_length=0.5, kind="bv") as rec:
        trail = []
        for k in range(4):
            t, n = 0.05 * k, 100 - 10 * k
            positions = rng.uniform(-0.05, 0.05, (n, 3)) + [0, 0, 0.25]
            rec.log_particles(t, positions, 10 ** rng.uniform(-6, -4, n), np.arange(n))
            trail.append(positions[0])
            rec.log_trails(t, [np.array(trail)] if k else [])
            rec.log_contacts(t, "wall_impact", [[0.1, 0.0, 0.1 * k]], [2e-5])
            rec.log_contacts(t, "headwall", [[0.05, 0.0, 0.0]], [4e-5])
            rec.log_scalars(t, n, {"injected": 100, "wall_impact": k + 1, "headwall": k,
                                   "exit": 3})
        rec.log_particles(0.2, positions, np.full(n, 1e-5), np.arange(n), colour_by="id")
        rec.log_scalar_series(np.array([0.25, 0.3]), [50, 40], [5, 6], [1, 2],
                              [0.95, float("nan")])
    rec.close()  # idempotent
    rec.log_particles(1.0, positions, np.full(n, 1e-5), np.arange(n))  # ignored after close
    assert rr.get_global_data_recording() is None, "must not create or use the global stream"
    entities = rrd_entities(path)
    for entity in ENTITIES:
        assert entity in entities, sorted(entities)
    assert "LineStrips3D:strips" in entities["/chamber"]
    assert "Points3D:positions" in entities["/world/particles"]
    assert "particle_id" in entities["/world/particles"]
    assert "Scalars:scalars" in entities["/stats/confinement"]


def test_a_file_opens_on_the_window_with_particles(tmp_path: Path) -> None:
    """The closing blueprint selects the first to the last frame with a live particle and loops
    over it, with the count axes from 0 to their largest value and the fraction 0..1."""
    path = tmp_path / "run.rrd"
    with RerunRecorder(path, chamber_radius=0.1, chamber_length=0.5, kind="bv") as rec:
        for k in range(10):
            n = 3 if 2 <= k <= 6 else 0
            rec.log_particles(0.01 * k, np.full((n, 3), 0.01), np.full(n, 1e-5), np.arange(n))
            rec.log_scalars(0.01 * k, n, {"injected": 3, "wall_impact": min(k, 4), "exit": 1})
    printed = subprocess.run([RERUN, "rrd", "print", "-vvv", str(path)], capture_output=True,
                             text=True).stdout
    assert "TimePanelBlueprint:time_selection" in printed
    assert "{min: 20000000, max: 60000000}" in printed  # 0.02 s .. 0.06 s, in ns
    assert "TimePanelBlueprint:loop_mode" in printed
    assert "[0.0, 1.05]" in printed  # the fraction's axis
    assert "[0.0, 4.2]" in printed  # 1.05 x the largest contact count


def test_unwritable_rrd_path_raises(tmp_path: Path) -> None:
    path = tmp_path / "missing" / "run.rrd"
    with pytest.raises(RecordingError, match="missing"):
        RerunRecorder(path, chamber_radius=0.1, chamber_length=0.5, kind="srm")


def test_colour_map_is_fixed_and_monotone() -> None:
    d = np.array([1e-7, 1e-6, 1e-5, 1e-4, 1e-3])
    colours = diameter_colours(d)
    assert np.array_equal(colours[0], colours[1]) and np.array_equal(colours[3], colours[4])
    assert np.array_equal(diameter_colours(d[2:3]), colours[2:3]), "same size, same colour"
    assert colours.dtype == np.uint8 and colours[3].sum() > colours[2].sum() > colours[1].sum()


def test_mcap_to_rrd(tmp_path: Path) -> None:
    bag = tmp_path / "run.mcap"
    write_bag(bag)
    rrd = tmp_path / "run.rrd"
    assert mcap_to_rrd(bag, rrd) == 5  # chamber size and kind from the bag's metadata
    entities = rrd_entities(rrd)
    for entity in set(ENTITIES) - {"/world/headwall"}:  # the bag has no headwall contact
        assert entity in entities, sorted(entities)
    explicit = tmp_path / "explicit.rrd"
    assert mcap_to_rrd(bag, explicit, chamber_radius=0.2, chamber_length=1.0, kind="srm") == 5
    rrd_entities(explicit)


def test_mcap_to_rrd_without_parameters_says_what_is_missing(tmp_path: Path) -> None:
    from particle_sim.recording.mcap_writer import McapRecorder

    bag = tmp_path / "bare.mcap"
    McapRecorder(bag).close()
    with pytest.raises(ValueError, match="particle_sim.parameters"):
        mcap_to_rrd(bag, tmp_path / "bare.rrd")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_file_opens_on_the_whole_chamber_with_its_colour_scale(tmp_path: Path) -> None:
    """The blueprint places the eye outside the chamber (1.45 L back), looking at its middle with
    the axis up; the legend (swatches and labels) is logged beside it."""
    path = tmp_path / "run.rrd"
    with RerunRecorder(path, chamber_radius=0.1, chamber_length=0.5, kind="bv") as rec:
        rec.log_particles(0.0, np.full((3, 3), 0.01), np.full(3, 1e-5), np.arange(3))
    entities = rrd_entities(path)
    assert "/legend/diameter" in entities and "/legend/labels" in entities
    printed = subprocess.run([RERUN, "rrd", "print", "-vvv", str(path)], capture_output=True,
                             text=True).stdout
    eye = printed[printed.index("EyeControls3D:position"):]
    assert "[0.0, 0.0, 1.0]" in eye  # eye_up: the chamber axis upright
    assert "[0.0, 0.0, 0.225]" in eye  # look_target: the chamber's middle (0.45 L)
    assert "[0.58, -0.435, 0.35]" in eye  # position: 0.725 m back, outside the 0.1 m wall


def test_a_viewer_url_streams_the_run_to_another_process(tmp_path: Path, ros_env) -> None:
    """`particle-sim run --rrd rerun+http://...` streams to a running Rerun server (here
    `rerun --save`, which writes what it receives): a third process gets the particles."""
    import signal
    import sys
    import time

    from conftest import REPO

    port, received = _free_port(), tmp_path / "received.rrd"
    server = subprocess.Popen([RERUN, "--bind", "127.0.0.1", "--port", str(port), "--save",
                               str(received)], stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 120
        while not received.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        run = subprocess.run(
            [sys.executable, "-m", "particle_sim.cli.main", "run", "--params",
             str(REPO / "msg_configs" / "bv_thesis.yaml"), "--request",
             str(REPO / "msg_configs" / "demo_requests" / "fig5-4_r0.1.yaml"), "--duration",
             "0.01", "--rrd", f"rerun+http://127.0.0.1:{port}/proxy"],
            capture_output=True, text=True, timeout=600, env=ros_env)
        assert run.returncode == 0, run.stdout + run.stderr
    finally:
        server.send_signal(signal.SIGINT)
        server.communicate(timeout=120)  # 20 s were too few at load average 20
    entities = rrd_entities(received, verify=False)
    assert "Points3D:positions" in entities["/world/particles"]
    assert "/chamber" in entities and "/stats/live" in entities


def test_serve_web_serves_the_web_viewer(tmp_path: Path) -> None:
    import urllib.request

    port = _free_port()
    with RerunRecorder("", chamber_radius=0.1, chamber_length=0.5, kind="bv",
                       serve_web=port) as rec:
        rec.log_particles(0.0, np.zeros((3, 3)), np.full(3, 1e-5), np.arange(3))
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as page:
            html = page.read().decode()
    assert "rerun" in html.lower()
