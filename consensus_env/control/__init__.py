"""The embedded controllers: the cited laws, the controller registry and the controller.

* :mod:`.laws` — eq. 6-8, 12-14, the PI servo, projection and robust modifications, as small
  pure functions;
* :mod:`.registry` — :data:`SERVOS`: each controller by name with its gain fields and state
  arrays (:data:`CONTROLLERS` its names);
* :mod:`.servos` — the paper's two servos, ``"dynamic"`` and ``"kinematic"``;
* :mod:`.joint_pd` — Remark 5's PD teleoperator, ``"joint_pd"``;
* :mod:`.controller` — :class:`Controller`, every arm's controller as one vectorised state machine.
"""

# the registrations, in the order of CONTROLLERS: the paper's servos first
from . import servos as _servos  # noqa: F401 - registers "dynamic" and "kinematic"

# isort: split
from . import joint_pd as _joint_pd  # noqa: F401 - registers "joint_pd"

# isort: split
from .._registry import Names
from .controller import Controller
from .laws import *  # noqa: F403 - the laws are the package's public surface
from .laws import __all__ as _laws
from .registry import SERVOS, Gain, Servo, State, gain_fields, register

#: The controller names, in registration order (``Scenario.controller`` takes these): a live view
#: of :data:`SERVOS`, so a servo registered later is in it (and in ``--controller``'s choices).
CONTROLLERS = Names(SERVOS)

__all__ = ["Controller", "CONTROLLERS", "SERVOS", "Servo", "Gain", "State", "gain_fields", "register", *_laws]
