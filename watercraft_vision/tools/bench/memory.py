"""CPU time and peak memory of a process and its descendants, from /proc (Linux)."""

import os


def proc_cpu_s(pid):
    """User + system CPU seconds of a process (and its live descendants)."""
    total = 0.0
    tick = os.sysconf('SC_CLK_TCK')
    for p in [pid] + descendants(pid):
        try:
            with open(f'/proc/{p}/stat') as f:
                fields = f.read().rsplit(')', 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
        except (OSError, IndexError, ValueError):
            continue
    return total


def descendants(pid):
    """PIDs of the live descendants of a process (children, grandchildren, ...)."""
    children = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as f:
                ppid = int(f.read().rsplit(')', 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def peak_rss_mb(pid):
    """Peak resident set size (VmHWM) of a process and its descendants, MB; None if gone."""
    total, seen = 0, False
    for p in [pid] + descendants(pid):
        try:
            with open(f'/proc/{p}/status') as f:
                for line in f:
                    if line.startswith('VmHWM:'):
                        total += int(line.split()[1])
                        seen = True
        except OSError:
            continue
    return total / 1024.0 if seen else None
