# Rendered from charts/cnmpc-fleet by `make deploy`. Do not edit by hand.
# The operator's identity.
apiVersion: v1
kind: ServiceAccount
metadata:
  namespace: fleets
  name: demo-operator
  labels:
    app.kubernetes.io/part-of: cnmpc-fleet
    app.kubernetes.io/instance: demo
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: cnmpc-fleet-0.1.0
    app.kubernetes.io/name: cnmpc-fleet-operator
    app.kubernetes.io/component: operator
