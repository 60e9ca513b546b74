"""Controllers, gains with structure, and closed loops."""

from .closedloop import ClosedLoop, close_loop
from .controllers import CONTROLLERS, Candidate, Controller, get_controller
from .gains import Gain, commute, numeric_gain, parse_gain, symbolic_gain

__all__ = ["CONTROLLERS", "Candidate", "ClosedLoop", "Controller", "Gain", "close_loop", "commute",
           "get_controller", "numeric_gain", "parse_gain", "symbolic_gain"]
