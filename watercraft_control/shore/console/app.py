"""``watercraft shore --console``: the shore station with the operator console in a browser."""

from watercraft_control.core.link.view_stream import VideoClient
from watercraft_control.shore.console.server import ConsoleServer


def run_console(station, key, boat_host, view_port, console_port, out=print):
    """Serve the console for ``station`` until SIGINT or SIGTERM; return the exit status.

    The station's heartbeat stays off until a console page is open and live.
    """
    view = VideoClient((boat_host, view_port), key.secret).start() if view_port else None
    server = ConsoleServer(station, view, port=console_port, log=out)
    try:
        out(f'console on http://127.0.0.1:{console_port}/ (open it in a browser on this '
            'machine; the heartbeat runs only while the page is open and visible)',
            flush=True)
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        if view is not None:
            view.stop()
    return 0
