"""The node under tracemalloc, for finding what its memory grows by (bench/soak.py --heap).

    python bench/traced_node.py OUT_DIR PERIOD_S [ROS ARGS]

Runs `particle_sim_node`; after PERIOD_S (start-up and warm-up done) a thread starts tracemalloc
(10 frames per allocation: only what is allocated from then on is traced, so the node is not
slowed while it starts), and every PERIOD_S from then writes to OUT_DIR/heap.csv the time, the
node's RSS and the traced Python heap (MB), and to OUT_DIR/heap_growth.txt the 25 allocation
sites holding the most of what was allocated since tracing began and is still alive, by line and
by traceback. RSS growing while the traced heap stays flat points below Python (native code,
the allocator).
"""

from __future__ import annotations

import sys
import threading
import time
import tracemalloc
from pathlib import Path

FRAMES = 10
TOP = 25


def _rss_mb() -> float:
    for line in Path('/proc/self/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024
    return float('nan')


def _watch(out: Path, period: float) -> None:
    start = time.monotonic()
    time.sleep(period)
    tracemalloc.start(FRAMES)
    with open(out / 'heap.csv', 'w') as csv:
        csv.write('minute,rss_mb,traced_mb,traced_peak_mb\n')
        while True:
            traced, peak = tracemalloc.get_traced_memory()
            minute = (time.monotonic() - start) / 60
            csv.write(f'{minute:.2f},{_rss_mb():.1f},{traced / 2**20:.1f},{peak / 2**20:.1f}\n')
            csv.flush()
            if minute * 60 > 1.5 * period:
                snapshot = tracemalloc.take_snapshot().filter_traces(
                    [tracemalloc.Filter(False, tracemalloc.__file__)])
                lines = [f'after {minute:.1f} min: alive, allocated since tracing began, by line:']
                lines += [str(s) for s in snapshot.statistics('lineno')[:TOP]]
                lines.append('\nby traceback (top 5):')
                for stat in snapshot.statistics('traceback')[:5]:
                    lines.append(str(stat))
                    lines += ['    ' + line for line in stat.traceback.format()]
                (out / 'heap_growth.txt').write_text('\n'.join(lines) + '\n')
            time.sleep(period)


def main() -> None:
    out, period = Path(sys.argv[1]), float(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    threading.Thread(target=_watch, args=(out, period), daemon=True).start()
    from particle_sim.ros.node import main as node_main

    node_main(['particle_sim_node'] + sys.argv[3:])


if __name__ == '__main__':
    main()
