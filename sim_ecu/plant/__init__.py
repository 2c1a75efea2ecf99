"""Simulated vehicle plant: double-track body, Magic Formula tyres, EV powertrain, friction brakes."""
from .vehicle_plant import PlantTruth, VehiclePlant

__all__ = ["PlantTruth", "VehiclePlant"]
