"""The dashboard's web server: Starlette routes over a `TeamView` that a
Zenoh session feeds.

Routes: `/` (the page, which polls `/api/state`), `/api/state` (JSON),
`/api/frame.jpg` (the simulator's newest top-down frame), `/metrics`
(Prometheus text format, read from the same view at scrape time) and
`/healthz`.
"""

from __future__ import annotations

import logging
from importlib import resources

from prometheus_client import CollectorRegistry
from prometheus_client.exposition import CONTENT_TYPE_LATEST, generate_latest
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, Response
from starlette.routing import Route

from camon.dashboard.state import TeamView

log = logging.getLogger("camon.dashboard")


class _Collector:
    def __init__(self, view: TeamView):
        self.view = view

    def collect(self):
        yield from self.view.metric_families()


def make_app(view: TeamView) -> Starlette:
    page = resources.files("camon.dashboard").joinpath("page.html").read_text(encoding="utf-8")
    registry = CollectorRegistry(auto_describe=False)
    registry.register(_Collector(view))

    async def index(request: Request) -> HTMLResponse:
        return HTMLResponse(page)

    async def state(request: Request) -> JSONResponse:
        return JSONResponse(view.snapshot(), headers={"Cache-Control": "no-store"})

    async def frame(request: Request) -> Response:
        jpeg = view.frame
        if jpeg is None:
            return Response("no frame from the simulator yet", status_code=404, media_type="text/plain")
        return Response(jpeg, media_type="image/jpeg", headers={"Cache-Control": "no-store"})

    async def metrics(request: Request) -> Response:
        return Response(generate_latest(registry), media_type=CONTENT_TYPE_LATEST)

    async def healthz(request: Request) -> JSONResponse:
        return JSONResponse({"ok": True, "sim": view.sim_state()})

    return Starlette(routes=[Route("/", index), Route("/api/state", state), Route("/api/frame.jpg", frame),
                             Route("/metrics", metrics), Route("/healthz", healthz)])


def attach(session, view: TeamView) -> list:
    """Feed `view` from a Zenoh session: every put under camon/<team>/** and
    the team's liveliness tokens (those already there included)."""
    import zenoh

    root = view.keys.root

    def on_sample(s) -> None:  # Zenoh's thread: the view only counts and decodes
        view.on_sample(str(s.key_expr), s.payload.to_bytes())

    def on_alive(s) -> None:
        key = str(s.key_expr)
        view.on_alive(key[len(root) + 1:] if key.startswith(root + "/") else key, s.kind == zenoh.SampleKind.PUT)

    cb = zenoh.handlers.Callback
    return [session.declare_subscriber(f"{root}/**", cb(on_sample, None, indirect=False)),
            session.liveliness().declare_subscriber(f"{root}/alive/**", cb(on_alive, None, indirect=False),
                                                    history=True)]


def serve(team: str, connect: list[str], host: str, port: int, config_file: str | None = None,
          listen: list[str] | None = None, mode: str = "client") -> int:
    """Run the dashboard until SIGINT/SIGTERM (uvicorn handles both)."""
    import uvicorn

    from camon.zconf import make_config, open_session

    view = TeamView(team)
    conf = make_config(mode, connect=connect, listen=listen or [], config_file=config_file)
    with open_session(conf, wait_s=30) as session:
        handles = attach(session, view)
        print(f"camon dashboard: team {team!r} on http://{host}:{port}/ (metrics at /metrics)", flush=True)
        try:
            uvicorn.Server(uvicorn.Config(make_app(view), host=host, port=port, log_level="warning",
                                          access_log=False)).run()
        finally:
            for h in handles:
                h.undeclare()
    return 0
