"""When the console may keep the boat alive: the shore heartbeat follows the operator's page.

The console is the shore station, so the heartbeat that keeps the boat armed must stop when
nobody can press KILL: when the page is closed, when its connection to the shore process is
lost (no ping for ``ping_timeout_s``), or when it has been hidden (another tab, minimised)
for longer than ``hidden_timeout_s``.  Pure: time is passed in.
"""

from dataclasses import dataclass

DEFAULT_PING_TIMEOUT_S = 1.5
DEFAULT_HIDDEN_TIMEOUT_S = 2.0


@dataclass
class _Page:
    last_ping_s: float
    visible: bool
    hidden_since_s: float = None


class ConsoleLiveness:
    """Tracks the open console pages and decides whether the heartbeat may go on.

    Parameters
    ----------
    ping_timeout_s : float
        A page that has not pinged for this long is gone.  Pages ping every 100 ms, but a
        browser slows the timers of a hidden tab to about one a second, so this must exceed
        1 s; a closed page or a dropped connection is seen at once by its socket.
    hidden_timeout_s : float
        A page hidden for longer than this no longer counts.
    """

    def __init__(self, ping_timeout_s=DEFAULT_PING_TIMEOUT_S,
                 hidden_timeout_s=DEFAULT_HIDDEN_TIMEOUT_S):
        if not ping_timeout_s > 0 or not hidden_timeout_s >= 0:
            raise ValueError('timeouts must be positive')
        self.ping_timeout_s = float(ping_timeout_s)
        self.hidden_timeout_s = float(hidden_timeout_s)
        self._pages = {}

    def ping(self, page_id, now_s, visible=True):
        """A page is there (and visible or not) at ``now_s``."""
        page = self._pages.get(page_id)
        if page is None:
            page = self._pages[page_id] = _Page(now_s, bool(visible))
        page.last_ping_s = now_s
        if visible:
            page.hidden_since_s = None
        elif page.visible or page.hidden_since_s is None:
            page.hidden_since_s = now_s
        page.visible = bool(visible)

    def close(self, page_id):
        """The page's connection closed."""
        self._pages.pop(page_id, None)

    def pages(self):
        return len(self._pages)

    def allowed(self, now_s):
        """``(True, '')`` while at least one page is live, else ``(False, why)``."""
        if not self._pages:
            return False, 'no console page open'
        reasons = []
        for page in self._pages.values():
            if now_s - page.last_ping_s > self.ping_timeout_s:
                reasons.append(f'page silent for {now_s - page.last_ping_s:.1f} s')
            elif page.hidden_since_s is not None \
                    and now_s - page.hidden_since_s > self.hidden_timeout_s:
                reasons.append(f'page hidden for {now_s - page.hidden_since_s:.1f} s')
            else:
                return True, ''
        return False, '; '.join(reasons)
