"""The experiments (``hexlink experiment``): the paper's tables and robustness tests (``paper``, through the real
processes in ``sitl_paper``), the sampled-controller study (``rate``), SMC against PID over a bad link
(``link_sweep``), on one in-process closed loop (``closed_loop``, faults on its sensor frames in ``sensor_link``)
with the paper's figures of merit (``metrics``) and plots (``plots``)."""
