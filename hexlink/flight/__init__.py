"""Flight in-process: the closed loop of a simulated vehicle and a controller without sockets (``closed_loop``:
continuous, sampled, or through the sim link's messages; faults on its sensor frames in ``sensor_link``), the
same loop for many vehicles at once compiled (``kernel``), a mission flown by the autopilot (``mission``), the
paper's controller variants (``variants``), figures of merit (``metrics``) and plots (``plots``)."""
