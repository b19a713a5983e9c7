"""Teaching by hand: the paper's human demonstrator, with the certificate computed as one goes.

- :mod:`ej_gym.teach.session`: :class:`TeachSession`, the model (pose, start, waypoints,
  certification, the growing :class:`~ej_gym.certificates.controller.CertifiedController` and Init
  coverage), with no pygame in it.
- :mod:`ej_gym.teach.app`: :class:`TeachApp`, the pygame window over a session (sliders,
  end-effector dragging, buttons and keys; headless with ``SDL_VIDEODRIVER=dummy``), drawing the
  layout and status of :mod:`ej_gym.teach.panel`.
- :mod:`ej_gym.teach.command`: :func:`run_teach`, the ``ej-gym teach`` command.
- :mod:`ej_gym.teach.record`: the waypoint file (JSON, versioned) and :class:`TeachDemonstrator`,
  which replays it as a :class:`~ej_gym.demonstrators.protocol.Demonstrator`.

Importing this package never imports pygame (the window imports it when it opens).
"""

from ej_gym.teach.app import TeachApp
from ej_gym.teach.command import run_teach
from ej_gym.teach.record import (
    WAYPOINT_FORMAT,
    WAYPOINT_VERSION,
    TaughtDemonstration,
    TeachDemonstrator,
    WaypointRecording,
    load_waypoint_file,
    save_waypoint_file,
)
from ej_gym.teach.session import TeachFiles, TeachResult, TeachSession, dls_ik

__all__ = [
    "WAYPOINT_FORMAT",
    "WAYPOINT_VERSION",
    "TaughtDemonstration",
    "TeachApp",
    "TeachDemonstrator",
    "TeachFiles",
    "TeachResult",
    "TeachSession",
    "WaypointRecording",
    "dls_ik",
    "load_waypoint_file",
    "run_teach",
    "save_waypoint_file",
]
