"""`particle-sim run --bag DIR` and `particle-sim replay DIR`: a split bag directory with a
thinned cloud, summarised, re-simulated exactly, viewed in Rerun split by split; a directory
with a split cut off by a kill; a bad directory."""

import shutil
import subprocess
from collections import Counter
from pathlib import Path

import pytest
import yaml
from rosbags.rosbag2 import Reader
from test_replay import BV, PARTICLES, REQUEST, VENV_BIN, particle_sim

from particle_sim.recording import iter_messages
from particle_sim.recording.resimulate import resimulate

SPLIT = 8_000  # bytes of messages per split: a few splits for a 0.2 s run


@pytest.fixture(scope='module')
def bag_dir(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp('replay_bag')
    (work / 'req.yaml').write_text(REQUEST)
    out = particle_sim('run', '--params', BV, '--request', 'req.yaml', '--duration', '0.2',
                       '--every', '0.002', '--bag', 'run', '--set',
                       f'record.max_bag_size={SPLIT}', '--set', 'record.cloud_rate=100.0',
                       cwd=work)
    assert out.returncode == 0, out.stderr
    assert 'bag: run' in out.stdout
    return work / 'run'


def test_run_bag_splits_and_thins_the_cloud(bag_dir):
    meta = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert len(meta['relative_file_paths']) >= 3
    with Reader(bag_dir) as reader:
        counts = Counter(c.topic for c, _, _ in reader.messages())
        assert sum(counts.values()) == reader.message_count
    # 100 frames of simulated time at 2 ms (plus t = 0), the cloud at 100 Hz of it: every 5th
    assert counts['/clock'] == 101 and counts[PARTICLES] == 21
    assert counts['/particle_sim/inject'] == 1


def test_replay_summary_of_a_directory(bag_dir):
    out = particle_sim('replay', bag_dir, cwd=bag_dir.parent)
    assert out.returncode == 0, out.stderr
    assert f'{PARTICLES}' in out.stdout and 'cut off' not in out.stdout
    assert 'record.max_bag_size: 8000' in out.stdout


def test_resimulate_a_directory_exactly(bag_dir):
    out = particle_sim('replay', bag_dir, '--resimulate', cwd=bag_dir.parent)
    assert out.returncode == 0, out.stdout + out.stderr
    assert 'reproduced: 21 frames' in out.stdout and 'deviation 0 m' in out.stdout


def test_rrd_of_a_directory_and_rerun_opens_each_split(bag_dir, tmp_path):
    out = particle_sim('replay', bag_dir, '--rrd', tmp_path / 'view.rrd', cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert '(21 particle frames)' in out.stdout
    for split in sorted(bag_dir.glob('*.mcap')):
        check = subprocess.run([str(VENV_BIN / 'rerun'), 'mcap', 'check', str(split)],
                               capture_output=True, text=True, timeout=60)
        assert check.returncode == 0, check.stdout + check.stderr


def test_a_killed_runs_open_split_is_read_too(bag_dir, tmp_path):
    """metadata.yaml as a killed writer leaves it: the last split not listed (and cut short)."""
    copy = tmp_path / 'killed'
    shutil.copytree(bag_dir, copy)
    meta_path = copy / 'metadata.yaml'
    meta = yaml.safe_load(meta_path.read_text())
    info = meta['rosbag2_bagfile_information']
    last = info['relative_file_paths'].pop()
    info['message_count'] -= info['files'].pop()['message_count']
    meta_path.write_text(yaml.safe_dump(meta))
    everything = list(iter_messages(bag_dir))
    with Reader(copy) as reader:
        listed = sum(1 for _ in reader.messages())
        assert listed == reader.message_count
    assert listed < len(list(iter_messages(copy))) == len(everything)
    assert resimulate(copy).ok
    with open(copy / last, 'r+b') as f:  # cut inside its first chunk: no message of it left
        f.truncate(300)
    assert len(list(iter_messages(copy))) == listed
    out = particle_sim('replay', copy, cwd=tmp_path)
    assert out.returncode == 0 and 'cut off' in out.stdout
    report = resimulate(copy)
    assert report.ok and report.frames < 21


def test_replay_refuses_a_directory_that_is_not_a_bag(tmp_path):
    (tmp_path / 'plain').mkdir()
    out = particle_sim('replay', tmp_path / 'plain', cwd=tmp_path)
    assert out.returncode == 2 and 'not a bag directory' in out.stderr
