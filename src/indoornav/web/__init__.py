"""``indoornav serve``: the single-path mode as a local web page over the results of a run.

The server (Flask, on Werkzeug's threaded WSGI server) lists the areas that have a floor
plan, shows an area's plan, plans between two clicked points (or rooms) with
:func:`indoornav.trajectories.plan_single` -- the function behind ``indoornav plan`` -- and
renders the views along the path on request with :class:`indoornav.rendering.Renderer` and
the dataset's camera. See :mod:`indoornav.web.app`.
"""

from .app import ServeError, create_app, serve

__all__ = ["ServeError", "create_app", "serve"]
