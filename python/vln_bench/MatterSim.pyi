from ._native import SimState as SimState, Simulator as Simulator, ViewPoint as ViewPoint
