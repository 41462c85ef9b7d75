# Rendered from charts/cnmpc-fleet by `make deploy`. Do not edit by hand.
# The namespace of the release (operator, proxy, planner and the example Fleet); apply it first.
apiVersion: v1
kind: Namespace
metadata:
  name: fleets
  labels:
    app.kubernetes.io/part-of: cnmpc-fleet
