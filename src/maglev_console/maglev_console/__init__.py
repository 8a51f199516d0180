"""The rig operator's console: a live web page for one rig (``./maglev console``).

:mod:`~maglev_console.frames` (server-side decimation, no ROS),
:mod:`~maglev_console.rig` (the rclpy client), :mod:`~maglev_console.server`
(aiohttp: the page, its WebSocket frames, the actions), ``static/`` (the page;
uPlot vendored under ``static/vendor/uplot`` with its MIT licence).
"""
