"""The simulator: the vehicle on one end of the sim link (``python -m sim``, ``hexlink sim``).

PWM in -> the ESC curve -> motors with lag and limits -> the rigid body (or the paper's eqs 2-7) with ground
contact, drag, wind and disturbances -> the sensors with seeded noise -> a sensor frame out, each controller
tick. ``params`` (the true vehicle: an airframe plus its physics), ``plants``, ``integrator``,
``disturbances``, ``noise`` and ``simulator`` are transport-free; ``serve`` runs them on a physics link
from ``links`` (``--protocol``), ``process`` is the program and ``options`` declares its options. It never
imports the flight controller.
"""
