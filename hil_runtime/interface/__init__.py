"""The interface map: the runtime's logical inputs and outputs bound to messages and signals of a DBC."""
from .catalogue import INPUTS, LOCKSTEP, OUTPUTS, Quantity
from .resolve import Binding, Interface, MessageBinding, load_interface, vehicle_interface

__all__ = ["INPUTS", "OUTPUTS", "LOCKSTEP", "Quantity", "Binding", "MessageBinding", "Interface", "load_interface",
           "vehicle_interface"]
