"""The live dashboard: `camon dashboard` and `camon run --dashboard`.

`state.TeamView` turns what crosses the wire into figures; `app` serves them
as a web page, JSON and Prometheus metrics.
"""

from camon.tools.dashboard.state import TeamView

__all__ = ["TeamView"]
