"""``watercraft bench``: stage timings against baselines, the graph over DDS, memory, kill latency.

``stages``: per-stage times on one core against the baselines, on synthetic scenes with
their truth beside the times; ``real_frames``: the whole vision step on real water-set
frames; ``graph``: the vision nodes as processes over DDS at 30 Hz
(drops, latencies, CPU); ``memory``: CPU time and peak memory from /proc; ``report``: the
tables; ``command``: everything in one run, the JSON document and the handler.
"""


def register(subparsers):
    parser = subparsers.add_parser(
        'bench', help='benchmark: stages vs baselines on one core, the graph over DDS, '
                      'memory, kill latency',
        description='Per-stage timings at 640x480 and 1280x720 on one core against the '
                    'baselines (Hough horizon, plain Otsu, the straightforward scale sweep) '
                    'as ratios; throughput and latency of the vision graph over DDS with '
                    '30 Hz 640x480 input; peak memory of each node; kill latency.')
    parser.add_argument('--json', metavar='FILE', help='also write the figures as JSON')
    parser.add_argument('--quick', action='store_true',
                        help='one scene per size, one repeat, 60 graph frames, 3 kill trials')
    parser.add_argument('--sizes', default='640x480,1280x720',
                        help='image sizes of the stage timings (default 640x480,1280x720)')
    parser.add_argument('--frames', type=int, default=None,
                        help='camera frames sent through the graph (default 300; 60 quick)')
    parser.add_argument('--no-graph', action='store_true', help='skip the graph over DDS')
    parser.add_argument('--no-kill', action='store_true', help='skip the kill latency part')
    parser.add_argument('--no-link', action='store_true',
                        help='skip the shore link part (needs root for network namespaces)')
    parser.add_argument('--no-console', action='store_true',
                        help='skip the console part (needs root and chromium)')
    parser.add_argument('--no-bags', action='store_true', help='skip the bag layer part')

    def handler(args):
        # Imported when run: the graph part loads rclpy, which no other command needs.
        from watercraft_vision.tools.bench.command import bench_command
        return bench_command(args)

    parser.set_defaults(handler=handler)
