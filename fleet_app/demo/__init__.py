"""`fleet demo`: the whole closed loop on one machine, without a cluster."""
