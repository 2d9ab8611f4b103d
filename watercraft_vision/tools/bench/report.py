"""The benchmark's figures as text tables."""

import textwrap

from watercraft_control.tools.kill_bench import format_table as format_kill_table


def _fmt(value, spec='.2f'):
    return '-' if value is None else format(value, spec)


def format_table(result):
    """The benchmark as text tables."""
    lines = []
    for size, part in result.get('stages', {}).items():
        lines.append(f'stages at {size}, one core (median ms over {part["scenes"]} scene(s))')
        lines.append(f'  {"stage":<22} {"ms":>9}')
        for name, s in part['stages'].items():
            lines.append(f'  {name:<22} {_fmt(s["ms"]):>9}')
        lines.append(f'  {"ratio baseline/ours (> 1: ours faster)":<58} {"x":>7}')
        for label, r in part['ratios'].items():
            lines.append(f'  {label + " (" + r["baseline"] + " / " + r["ours"] + ")":<58} '
                         f'{_fmt(r["ratio"]):>7}')
        acc = ', '.join(f'{k} {_fmt(v) if isinstance(v, float) else v}'
                        for k, v in part['accuracy'].items())
        lines.extend(textwrap.wrap(f'accuracy against the scene truth: {acc}', 96,
                                   initial_indent='  ', subsequent_indent='    '))
    real = result.get('real_frames')
    if real is not None:
        if not real.get('available'):
            lines.append(f'real frames: not run ({real.get("reason")})')
        else:
            lines.append(f'real frames at {real["size"]}, one core (median ms over '
                         f'{real["frames"]} water-set frames, through Pipeline): ' + ', '.join(
                             f'{k} {_fmt(v)}' for k, v in real['stages'].items())
                         + f'; whole vision step {_fmt(real["total_ms"])}')
    graph = result.get('graph')
    if graph is not None:
        if not graph.get('available'):
            lines.append(f'graph over DDS: not run ({graph.get("reason")})')
        else:
            lines.append(f'graph over DDS: {graph["frames_sent"]} frames '
                         f'{graph["width"]}x{graph["height"]} at '
                         f'{_fmt(graph["input_rate_hz"], ".1f")} Hz')
            lines.append(f'  {"topic":<18} {"received":>9} {"median ms":>10} {"p95 ms":>8} '
                         f'{"max ms":>8}')
            for t, s in graph['topics'].items():
                lat = s['latency_ms']
                lines.append(f'  {t:<18} {s["received"]:>9} {_fmt(lat["median"]):>10} '
                             f'{_fmt(lat["p95"]):>8} {_fmt(lat["max"]):>8}')
            lines.append('  frames into but not out of each node: ' + ', '.join(
                f'{k} {v}' for k, v in graph['drops'].items()))
            lines.append('  (outputs the bench listener missed though later stages had them: '
                         + ', '.join(f'{k} {v}' for k, v in graph.get('listener_missed',
                                                                       {}).items()) + ')')
            lines.append('  stage latency (median ms): ' + ', '.join(
                f'{k} {_fmt(v)}' for k, v in graph['stage_latency_ms'].items()))
            e2e = graph['end_to_end_ms']
            lines.append(f'  end to end (image stamp -> vision/obstacles): median '
                         f'{_fmt(e2e["median"])} ms, p95 {_fmt(e2e["p95"])} ms')
            lines.append(f'  {"node":<16} {"peak RSS MB":>12} {"CPU %":>7}')
            for name, s in graph['nodes'].items():
                lines.append(f'  {name:<16} {_fmt(s["peak_rss_mb"], ".1f"):>12} '
                             f'{_fmt(s["cpu_percent"], ".0f"):>7}')
    kill = result.get('kill')
    if kill is not None:
        if not kill.get('available'):
            lines.append(f'kill latency: not run ({kill.get("reason")})')
        else:
            lines.append(format_kill_table(kill))
    link = result.get('link')
    if link is not None:
        if not link.get('available'):
            lines.append(f'shore link: not run ({link.get("reason")})')
        else:
            lines.append(f'shore link ({link.get("link")}):')
            for key in ('kill_from_shore', 'cut_link'):
                lines.append(f'  {key}: {_compact(link.get(key))}')
    console = result.get('console')
    if console is not None:
        if not console.get('available'):
            lines.append(f'operator console: not run ({console.get("reason")})')
        else:
            k = console.get('kill_press_to_wire_ms') or {}
            lines.append(f'operator console ({console.get("link")}): KILL press in the '
                         f'browser to both switches off: median {k.get("median")} ms, worst '
                         f'{k.get("worst")} ms over {console.get("trials")} trials (target '
                         f'median < 200 ms); shore process '
                         f'{console.get("shore_cpu_percent_of_one_core")} % of a core at '
                         f'{console.get("page_frames_per_s")} pictures/s in the page')
    bags = result.get('bags')
    if bags is not None:
        if not bags.get('available'):
            lines.append(f'bags: not run ({bags.get("reason")})')
        else:
            lines.append('bags:')
            lines.extend('  ' + line for line in bags.get('lines', []))
    return '\n'.join(lines)


def _compact(value):
    if isinstance(value, dict):
        return ', '.join(f'{k} {v}' for k, v in value.items() if not isinstance(v, list))
    return str(value)
