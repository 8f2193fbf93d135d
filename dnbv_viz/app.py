"""The DNBV Studio server: one Viser server, the shared library, and one session per browser.

The app is assembled here and nowhere else: `Library` (what every session shares), `Session`
(state, controllers, 3D view and GUI folders of one browser), and the server's lifecycle. A
new GUI folder is one module in `dnbv_viz/panels/` plus one line in `dnbv_viz.session.Panels`.
"""

from __future__ import annotations

import contextlib
import io
import ipaddress
import sys
import threading
import time
from pathlib import Path

import viser

from dnbv_viz.recording import embed_html
from dnbv_viz.session import Session
from dnbv_viz.sources import Catalog, Library, label_files, read_labels
from dnbv_viz.state import Display
from dnbv_viz.worker import Worker
from planner.base.errors import InputError

__all__ = ["Studio", "embed_html", "is_loopback", "serve"]


def is_loopback(host: str) -> bool:
    if host in ("localhost", "localhost.localdomain"):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Studio:
    """The app. ``launch()`` opens the first scene; ``stop()`` ends the server and the workers.

    dataset_dir: the dataset folder (default <repo>/datasets). catalog: what the scene dropdown
    offers (default `Catalog(dataset_dir)`). exports_dir: where Export writes (default
    <repo>/static/exports). animate: play the robot's move in a loop. preload: load the other
    scenes in the background (fast switching, agreement over all of them).
    per_client: one session per browser (`dnbv serve`); False: one session on the server, which
    every browser shares (the server-side tests and the benchmark drive it without a browser).
    display: the drawing options each session starts with (`dnbv_viz.state.Display`).
    """

    def __init__(
        self,
        dataset_dir: Path | None = None,
        host: str = "127.0.0.1",
        port: int = 8080,
        catalog: Catalog | None = None,
        exports_dir: Path | None = None,
        animate: bool = True,
        preload: bool = True,
        verbose: bool = False,
        per_client: bool = True,
        display: Display | None = None,
    ):
        catalog = catalog if catalog is not None else Catalog(dataset_dir)
        self.library = Library(catalog, dataset_dir, exports_dir)
        self.display = display if display is not None else Display(animate=animate)
        self.verbose, self.per_client = verbose, per_client
        self.preload_enabled = preload
        self.first_scene: str | None = None
        with contextlib.redirect_stdout(io.StringIO() if not verbose else sys.stdout):
            self.server = viser.ViserServer(host=host, port=port, label="DNBV Studio", verbose=verbose)
        # A client can ask Viser for a public share URL (a tunnel to the internet) even with the
        # share button hidden: a labelling tool bound to 127.0.0.1 must not offer that.
        self.server.request_share_url = self._refuse_share_url
        self.server.scene.set_up_direction("+z")
        self.sessions: dict[int, Session] = {}
        self._lock = threading.Lock()
        self._launched = threading.Event()
        self._preloader = Worker("preload")
        self.session: Session | None = None
        if per_client:
            self.server.gui.configure_theme(control_width="large", show_share_button=False)
            self.server.on_client_connect(self._connect)
            self.server.on_client_disconnect(self._disconnect)
        else:
            self.session = Session(self.server, self.library, self.display, verbose=verbose)

    # ------------------------------------------------------------------ lifecycle
    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.server.get_host()
        shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
        return f"http://{shown}:{self.port}"

    def launch(self, wait: bool = True, scene: str | None = None) -> None:
        """Open ``scene`` (or the catalogue's first) in the shared session, or remember it for each
        browser's; then preload the other static scenes in the background if enabled."""
        self.first_scene = scene
        if self.session is not None:
            self.session.open(scene, wait=wait)
        self._launched.set()
        if self.preload_enabled:
            self._preloader.submit(self._preload)

    def _preload(self) -> None:
        """Load every static scene once (switching is then instant and the agreement covers every
        scene); errors are kept per scene and shown in each session's status."""
        for name in self.library.catalog.static_names():
            if self._preloader.stopped:
                return
            with contextlib.suppress(Exception):
                self.library.static(name)
            for session in self.all_sessions():
                session.ctx.refresh_errors()

    def all_sessions(self) -> list[Session]:
        with self._lock:
            sessions = list(self.sessions.values())
        return sessions + ([self.session] if self.session is not None else [])

    def session_of(self, client_id: int) -> Session:
        with self._lock:
            return self.sessions[client_id]

    def _connect(self, client: viser.ClientHandle) -> None:
        session = Session(client, self.library, self.display, verbose=self.verbose)
        with self._lock:
            self.sessions[client.client_id] = session
        self._launched.wait(timeout=60)
        session.open(self.first_scene, wait=False)

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            session = self.sessions.pop(client.client_id, None)
        if session is not None:
            session.stop()

    def stop(self) -> None:
        self._preloader.stop(timeout=0.5)
        for session in self.all_sessions():
            session.stop()
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()

    def _refuse_share_url(self, verbose: bool = True) -> None:
        for session in self.all_sessions():
            session.ctx.notify("Share URL", "public share links are disabled in DNBV Studio", "warning")
        return None


def label_file_problems(dataset_dir: Path | None) -> list[str]:
    """One line per label file that cannot be read (reported at start-up; never overwritten)."""
    problems = []
    for path in label_files(dataset_dir):
        try:
            read_labels(path)
        except InputError as error:
            problems.append(f"{error} — the file is kept unchanged")
    return problems


def serve(
    dataset_dir: Path | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    extra: dict | None = None,
    first: str | None = None,
    mocap_benchmark: Path | None = None,
    mocap_dir: Path | None = None,
) -> int:
    """`dnbv serve`: start the app, print its URL, run until Ctrl-C. extra: more catalogue entries
    (`Catalog`'s), e.g. a recording; first: the entry each browser opens on; mocap_benchmark,
    mocap_dir: the recorded people's built caches and their recordings (`Catalog`'s)."""
    catalog = Catalog(dataset_dir, extra=extra, mocap_benchmark=mocap_benchmark, mocap_dir=mocap_dir)
    studio = Studio(dataset_dir=dataset_dir, host=host, port=port, catalog=catalog)
    print(f"DNBV Studio: {studio.url}", flush=True)
    if not is_loopback(host):
        print(
            f"dnbv serve: warning: listening on {host}, reachable from other machines; the app has no "
            "authentication (anyone who can connect can label and export)",
            file=sys.stderr,
            flush=True,
        )
    if studio.library.catalog.status:
        print(f"dnbv serve: {studio.library.catalog.status}", file=sys.stderr, flush=True)
    for problem in label_file_problems(dataset_dir):
        print(f"dnbv serve: warning: {problem}", file=sys.stderr, flush=True)
    studio.launch(wait=False, scene=first)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        studio.stop()
    return 0
