"""Helpers for tests and benchmarks: wait on conditions with deadlines, never fixed sleeps."""

import time


def wait_for(predicate, timeout_s, interval_s=0.01, description='condition'):
    """Poll ``predicate()`` until it is true; raise TimeoutError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise TimeoutError(f'{description} not met within {timeout_s:.1f} s')
        time.sleep(interval_s)


def spin_until(executor, predicate, timeout_s, description='condition'):
    """Spin ``executor`` (an rclpy executor) until ``predicate()``; TimeoutError otherwise."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() >= deadline:
            raise TimeoutError(f'{description} not met within {timeout_s:.1f} s')
        executor.spin_once(timeout_sec=0.02)
    return True
