"""The benchmarks (``hexlink bench``): headless flight speed against a numpy floor (``headless``), the batch
kernel's vehicle-steps per second against the per-vehicle path (``kernel``), the lockstep
pair against the wire limit (``lockstep``), and the realtime pair's timing against the machine's floor
(``realtime``). Figures are printed with ratios to a floor measured in the same run, never asserted."""
