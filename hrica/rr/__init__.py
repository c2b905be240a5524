r"""Robot Raconteur: drive a robot over the network the way the paper did (optional ``rr`` extra).

In the paper the controller runs on a PC and talks to the robot's controller through Robot
Raconteur at 500 Hz. This subpackage provides both ends, speaking the **standard** robot
interface ``com.robotraconteur.robotics.robot.Robot`` of the companion definitions:

- :class:`SimRobotServer` / :class:`SimulatedRobotService` (``hrica serve-sim``): the
  velocity-controlled robot of eq 1 on its own 500 Hz clock, with a 20 ms command timeout and
  refusal of commands outside the limits.
- :class:`RemoteRobot`: the controller as a client of *any* robot implementing that interface
  (the simulated one or a real Robot Raconteur driver), and :func:`run_remote_loop`, the
  fixed-rate read θ → compute u → write u loop, which rides through late states (u = 0,
  hold, resume) and halts only after ``loss_timeout`` (0.5 s) without one.

Real time on a busy PC: both ends freeze the garbage collector after set-up and run their
threads in the real-time class where the OS permits it (``serve-sim`` always, the loop with
``realtime=True``); why, with the measurements, in :mod:`hrica._realtime`. The client's
``robot_state`` wire converts a state only when it is read and new (:mod:`hrica.rr.wire`;
Robot Raconteur's own callback converted all 500 states/s on its threads, with the GIL).

Needs ``pip install 'robotraconteur>=1.2' 'robotraconteurcompanion>=0.4'``; importing
``hrica.rr`` without them raises :class:`MissingDependencyError` saying so.

Security and authentication
---------------------------
``hrica serve-sim`` listens on loopback (127.0.0.1) only, by default. To accept connections
from other machines you must ask for it explicitly *and* give a password file; every client
must then log in (Robot Raconteur's ``requirevaliduser`` policy):

1. Create a password file, one user per line ``<username> <md5 of password> <privileges>``
   (``_`` for no privileges); in Python ``hrica.rr.password_file_line("operator", "S3cret")``
   returns that line; from a shell::

       printf 'operator %s _\n' "$(printf %s 'S3cret' | md5sum | cut -d' ' -f1)" > robot.passwd
       chmod 600 robot.passwd

2. Serve on all interfaces with it (``--host 0.0.0.0`` without ``--password-file`` is
   refused; Robot Raconteur's TCP transport listens on loopback or on all interfaces)::

       hrica serve-sim --robot dia10_left --host 0.0.0.0 --port 58660 --password-file robot.passwd

   (``--password-file`` on loopback also makes authentication mandatory.)

3. Connect with the credentials: ``RemoteRobot(url, robot, username="operator",
   password="S3cret")``. Without them, or with wrong ones, the connection is refused with
   :class:`RobotAuthenticationError`.

Caveats: the file stores unsalted MD5 digests (Robot Raconteur's format), so protect it like
a password; and plain ``rr+tcp`` is not encrypted, so the password and the traffic cross the
network in clear: use it on a trusted robot-cell network (Robot Raconteur's TLS, ``rrs+tcp``
with node certificates, is not configured by hrica).
"""

from .backend import require_robotraconteur
from .errors import (
    MissingDependencyError,
    RemoteRobotError,
    RobotAuthenticationError,
    RobotConnectionError,
    RobotFaultError,
    RobotMismatchError,
    ServiceLostError,
)

require_robotraconteur()

from .auth import password_file_line, read_password_file  # noqa: E402
from .gaps import GapHistogram  # noqa: E402
from .loop import RemoteCycle, RemoteLoopStats, run_remote_loop  # noqa: E402
from .remote_robot import RemoteRobot, RemoteState  # noqa: E402
from .server import DEFAULT_PORT, SERVICE_NAME, SimRobotServer  # noqa: E402
from .service_process import SimServiceProcess  # noqa: E402
from .sim_service import SimulatedRobotService  # noqa: E402

__all__ = [
    "DEFAULT_PORT",
    "SERVICE_NAME",
    "GapHistogram",
    "MissingDependencyError",
    "RemoteCycle",
    "RemoteLoopStats",
    "RemoteRobot",
    "RemoteRobotError",
    "RemoteState",
    "RobotAuthenticationError",
    "RobotConnectionError",
    "RobotFaultError",
    "RobotMismatchError",
    "ServiceLostError",
    "SimRobotServer",
    "SimServiceProcess",
    "SimulatedRobotService",
    "password_file_line",
    "read_password_file",
    "run_remote_loop",
]
