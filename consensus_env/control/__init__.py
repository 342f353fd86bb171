"""The paper's embedded controller: the cited laws, the servo registry and the controller.

* :mod:`.laws` — eq. 6-8, 12-14, the PI servo, projection and robust modifications, as small
  pure functions;
* :mod:`.servos` — the joint-level laws by controller name (:data:`SERVOS`, :data:`CONTROLLERS`);
* :mod:`.controller` — :class:`Controller`, every arm's controller as one vectorised state machine.
"""

from .controller import Controller
from .laws import *  # noqa: F403 - the laws are the package's public surface
from .laws import __all__ as _laws
from .servos import CONTROLLERS, SERVOS, Servo

__all__ = ["Controller", "CONTROLLERS", "SERVOS", "Servo", *_laws]
