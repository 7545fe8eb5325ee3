"""
A real headless browser for the report tests: Debian's chromium over the DevTools protocol.

The protocol runs over a pipe (``--remote-debugging-pipe``: JSON messages separated by NUL on
file descriptors 3 and 4), so no port is opened and no websocket library is needed. Every
console message, uncaught exception, log entry and network request of the page is recorded.
Name resolution is mapped to nowhere: a page that tries the network fails to load the
resource (and the request is recorded) instead of reaching the internet.
"""

import base64
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time

CANDIDATES = ('chromium', 'chromium-browser', 'google-chrome', 'google-chrome-stable')
LOCAL_SCHEMES = ('file:', 'data:', 'blob:', 'about:')


def find_chromium():
    """Return the path of a chromium executable, or None."""
    env = os.environ.get('SINAFLEX_CHROMIUM')
    if env:
        return env if os.access(env, os.X_OK) else None
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def install_chromium(log):
    """
    Install Debian's chromium with apt-get when running as root; return its path or None.

    Says on ``log`` (a callable) what it did or why it could not.
    """
    if os.geteuid() != 0 or not shutil.which('apt-get'):
        log('not root or no apt-get: cannot install chromium')
        return None
    env = dict(os.environ, DEBIAN_FRONTEND='noninteractive')
    for cmd in (['apt-get', 'install', '-y', '-qq', '--no-install-recommends', 'chromium'],
                ['apt-get', 'update', '-qq'],
                ['apt-get', 'install', '-y', '-qq', '--no-install-recommends', 'chromium']):
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
        if r.returncode == 0 and cmd[1] == 'install':
            break
        if r.returncode != 0 and cmd[1] == 'update':
            log(f'apt-get update failed: {r.stderr.strip()[-300:]}')
            return None
    path = find_chromium()
    if not path:
        log(f'apt-get install chromium failed: {r.stderr.strip()[-300:]}')
    return path


class BrowserError(RuntimeError):
    """The browser did not answer or did not start."""


class Browser:
    """One chromium process; :meth:`open` loads a page in a fresh tab and reports on it."""

    def __init__(self, executable, width=1280, height=900):
        self.width, self.height = width, height
        self._profile = tempfile.mkdtemp(prefix='sinaflex-chromium-')
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()

        def wire():
            # The DevTools pipe: the browser reads fd 3 and writes fd 4.
            os.dup2(to_child_r, 3)
            os.dup2(from_child_w, 4)
            os.setsid()
        args = [executable, '--headless', '--remote-debugging-pipe', '--no-sandbox',
                f'--user-data-dir={self._profile}', f'--window-size={width},{height}',
                '--no-first-run', '--no-default-browser-check', '--disable-extensions',
                '--disable-background-networking', '--disable-component-update',
                '--disable-sync', '--disable-default-apps', '--mute-audio',
                '--hide-scrollbars', '--disable-dev-shm-usage',
                # WebGL without a GPU: the software rasteriser (3-D figures draw with WebGL).
                '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
                '--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE localhost',
                '--allow-file-access-from-files', 'about:blank']
        self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, pass_fds=(3, 4),
                                     preexec_fn=wire)
        os.close(to_child_r)
        os.close(from_child_w)
        self._next_id = 0
        self._lock = threading.Lock()
        self._replies = {}
        self._events = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        threading.Thread(target=self.proc.stderr.read, daemon=True).start()
        self.call('Target.setDiscoverTargets', {'discover': True}, timeout=30)

    def _read(self):
        buf = b''
        while True:
            try:
                chunk = os.read(self._from_child, 1 << 20)
            except OSError:
                chunk = b''
            if not chunk:
                with self._cond:
                    self._closed = True
                    self._cond.notify_all()
                return
            buf += chunk
            while b'\0' in buf:
                raw, buf = buf.split(b'\0', 1)
                msg = json.loads(raw)
                with self._cond:
                    if 'id' in msg:
                        self._replies[msg['id']] = msg
                    else:
                        self._events.append(msg)
                    self._cond.notify_all()

    def call(self, method, params=None, session=None, timeout=30):
        """Send one DevTools command and return its result."""
        with self._lock:
            self._next_id += 1
            mid = self._next_id
        msg = {'id': mid, 'method': method, 'params': params or {}}
        if session:
            msg['sessionId'] = session
        os.write(self._to_child, json.dumps(msg).encode() + b'\0')
        deadline = time.monotonic() + timeout
        with self._cond:
            while mid not in self._replies:
                left = deadline - time.monotonic()
                if left <= 0 or getattr(self, '_closed', False):
                    raise BrowserError(f'{method}: no answer from the browser')
                self._cond.wait(left)
            reply = self._replies.pop(mid)
        if 'error' in reply:
            raise BrowserError(f'{method}: {reply["error"]}')
        return reply.get('result', {})

    def events(self, session):
        """Return the events received so far for ``session``."""
        with self._cond:
            return [e for e in self._events if e.get('sessionId') == session]

    def evaluate(self, session, expression, timeout=30):
        """Evaluate a JavaScript expression in the page; return its value (JSON)."""
        r = self.call('Runtime.evaluate', {'expression': expression, 'returnByValue': True,
                                           'awaitPromise': True}, session, timeout)
        if 'exceptionDetails' in r:
            raise BrowserError(f'evaluate: {r["exceptionDetails"]}')
        return r['result'].get('value')

    def open(self, url, wait_for=None, timeout=60):
        """
        Load ``url`` in a new tab; return a :class:`PageVisit`.

        ``wait_for``: a JavaScript expression polled after the load event until it is true
        (e.g. every figure drawn), within ``timeout`` seconds.
        """
        target = self.call('Target.createTarget', {'url': 'about:blank'})['targetId']
        session = self.call('Target.attachToTarget', {'targetId': target,
                                                      'flatten': True})['sessionId']
        for domain in ('Page', 'Runtime', 'Log', 'Network'):
            self.call(f'{domain}.enable', session=session)
        self.call('Emulation.setDeviceMetricsOverride',
                  {'width': self.width, 'height': self.height, 'deviceScaleFactor': 1,
                   'mobile': False}, session)
        t0 = time.monotonic()
        self.call('Page.navigate', {'url': url}, session)
        deadline = t0 + timeout
        while not any(e['method'] == 'Page.loadEventFired' for e in self.events(session)):
            if time.monotonic() > deadline:
                raise BrowserError(f'{url}: no load event in {timeout} s')
            time.sleep(0.02)
        loaded = time.monotonic() - t0
        ready = loaded
        if wait_for:
            while not self.evaluate(session, f'Boolean({wait_for})'):
                if time.monotonic() > deadline:
                    raise BrowserError(f'{url}: {wait_for} not true in {timeout} s')
                time.sleep(0.05)
            ready = time.monotonic() - t0
        return PageVisit(self, target, session, url, loaded, ready)

    def close(self):
        """Stop the browser (its process group) and remove its profile."""
        try:
            self.call('Browser.close', timeout=5)
        except BrowserError:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, 9)
            self.proc.wait()
        for fd in (self._to_child, self._from_child):
            try:
                os.close(fd)
            except OSError:
                pass
        shutil.rmtree(self._profile, ignore_errors=True)


class PageVisit:
    """What one page did: console messages, exceptions, requests; screenshots of it."""

    def __init__(self, browser, target, session, url, load_s, ready_s):
        self.browser, self.target, self.session, self.url = browser, target, session, url
        self.load_s, self.ready_s = load_s, ready_s

    def _events(self, method):
        return [e['params'] for e in self.browser.events(self.session) if e['method'] == method]

    def console_errors(self, levels=('error', 'assert')):
        """
        Return console errors, uncaught exceptions and error log entries.

        ``levels=('error', 'assert', 'warning')`` adds the warnings (chromium's own advice,
        e.g. on canvas read-backs, comes as a log warning).
        """
        out = []
        for p in self._events('Runtime.consoleAPICalled'):
            if p['type'] in levels:
                out.append(f"console.{p['type']}: "
                           + ' '.join(str(a.get('value', a.get('description', '')))
                                      for a in p['args']))
        for p in self._events('Runtime.exceptionThrown'):
            d = p['exceptionDetails']
            out.append(f"exception: {d.get('exception', {}).get('description', d['text'])}")
        for p in self._events('Log.entryAdded'):
            if p['entry']['level'] in levels:
                out.append(f"log.{p['entry']['level']}: {p['entry']['text']}")
        return out

    def network_requests(self):
        """Return the URLs of every request that would leave the machine."""
        return [p['request']['url'] for p in self._events('Network.requestWillBeSent')
                if not p['request']['url'].startswith(LOCAL_SCHEMES)]

    def evaluate(self, expression):
        """Evaluate JavaScript in the page."""
        return self.browser.evaluate(self.session, expression)

    def screenshot(self, clip=None):
        """Return a PNG of the viewport, or of ``clip`` (x, y, width, height in page px)."""
        params = {'format': 'png', 'captureBeyondViewport': clip is not None}
        if clip:
            x, y, w, h = clip
            params['clip'] = {'x': x, 'y': y, 'width': w, 'height': h, 'scale': 1}
        data = self.browser.call('Page.captureScreenshot', params, self.session, 60)['data']
        return base64.b64decode(data)

    def mouse_move(self, x, y):
        """Move the mouse to (x, y) in viewport pixels, as a user's pointer does."""
        for dx in (-3, 0):
            self.browser.call('Input.dispatchMouseEvent',
                              {'type': 'mouseMoved', 'x': x + dx, 'y': y}, self.session)

    def close(self):
        """Close the tab."""
        self.browser.call('Target.closeTarget', {'targetId': self.target})


def ink_fraction(png_bytes, background=(255, 255, 255), tolerance=12):
    """Return the fraction of pixels that differ from ``background`` (0: blank)."""
    import numpy as np
    from PIL import Image
    img = np.asarray(Image.open(io.BytesIO(png_bytes)).convert('RGB'), dtype=np.int16)
    diff = np.abs(img - np.asarray(background, np.int16)).max(axis=2)
    return float((diff > tolerance).mean())


def distinct_colours(png_bytes):
    """Return the number of distinct RGB colours in a PNG."""
    import numpy as np
    from PIL import Image
    img = np.asarray(Image.open(io.BytesIO(png_bytes)).convert('RGB')).reshape(-1, 3)
    return int(len(np.unique(img.astype(np.int64) @ np.array([65536, 256, 1]))))


# The reports the browser opens are made as a user makes them: one sinaflex-workspace verb
# per process (bench/report_bench.py and test_reports_browser.py share these).
SMALL_DESIGN_SPACE = """\
parameters:
  links.upper_arm_length_m: [0.12, 0.26]
  links.forearm_length_m: [0.10, 0.22]
constraints:
  min_envelope_mm: [400, 350, 400]
objectives: [translational_gci, envelope_volume_m3]
"""


def run_workspace_cli(*argv, timeout=600):
    """Run ``sinaflex-workspace ARGV`` in its own process; return the CompletedProcess."""
    return subprocess.run([sys.executable, '-c', 'import sys; from sinaflex_master_analysis.cli '
                           'import main; sys.exit(main())', *argv], capture_output=True,
                          text=True, timeout=timeout)
