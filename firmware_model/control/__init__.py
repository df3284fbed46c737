"""The control laws, transport-free: the paper's SMC and PID (``controllers``), their gains as data (``gains``),
the mixer from the airframe's rotor table (``mixer``), and one tick from a sensor frame to six PWMs
(``control_law``). The controller process, the experiments and the tests all run this code."""
