"""The experiments (``hexlink experiment``): the paper's tables and robustness tests (``paper``, through the real
processes in ``sitl_paper``), the sampled-controller study (``rate``), SMC against PID over a bad link
(``link_sweep``) and ArduCopter against both (``vs_ardupilot``), on the in-process flight of ``hexlink.flight``."""
