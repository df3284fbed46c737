"""The ground-station side of hexlink itself: a small client over pymavlink that waits for acks and retries
(``client``: what the demo, scenario files and tests fly with) and the one-shot commands built on it
(``commands``: `hexlink arm | takeoff | land | mode | param | watch`)."""
