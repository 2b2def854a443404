"""A 30-second soak of the node: loop-mode streaming with recording."""
import pytest
import rclpy

# The soak is bench/soak.py's, run short here (the bench runs 10 minutes).
from bench import soak  # noqa: E402,I100

SECONDS = 30.0
RUN_SECONDS = 7.5
RATE = 1000.0
LOOP = 1.0
# The first run is the warm-up (first-time allocations, DDS discovery).
WARMUP = RUN_SECONDS
# RSS growth from the end of the first run to the end of the last, at most: the 10-minute
# soak's bound; a leak of 10 bytes per sample per topic would be 2 MB here.
RSS_GROWTH = 5 * 2**20


@pytest.fixture(scope='module')
def figures(tmp_path_factory):
    work = tmp_path_factory.mktemp('soak')
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        found = soak.soak(SECONDS, RUN_SECONDS, RATE, LOOP, WARMUP, str(work / 'bags'),
                          str(work / 'node.log'), context=context)
    finally:
        rclpy.try_shutdown(context=context)
    return found, soak.summary(found)


def test_every_sample_of_every_loop(figures):
    found, summary = figures
    runs = found['runs']
    assert len(runs) == 4
    count = round(LOOP * RATE) + 1
    for run in runs:
        # Each run went round its loop several times, and its stop came at once.
        assert run['published'] >= 5 * count, run
        assert run['lost'] == 0, run['problems']
        # Every stamp was the run start + n/rate across loop ends, every loop like the first.
        assert run['problems'] == [], run['problems']
    assert summary['lost'] == 0


def test_bags_readable_and_whole(figures):
    found, _ = figures
    assert found['bag_dirs'] == len(found['runs'])
    for run, (reads, problems) in zip(found['runs'], found['bags']):
        assert problems == []
        assert reads == 3 * run['published'] + 2  # and the run's path and markers


def test_memory_and_fds_steady(figures):
    found, summary = figures
    print(f'RSS growth {summary["rss_growth"] / 2**20:+.3f} MiB (peak '
          f'{summary["rss_peak_growth"] / 2**20:+.3f}), fds at run ends '
          f'{summary["fd_run_ends"]}')
    assert summary['rss_growth'] < RSS_GROWTH
    # A bag's file is open only during its run: at every run end the same fds are open.
    assert len(set(summary['fd_run_ends'])) == 1
    assert found['exit'] == 0
