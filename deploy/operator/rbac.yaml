# Least privilege for `fleet operator`: every rule says which call needs it.
# tests/cluster/test_operator_rbac.py checks, from the apiserver's audit log, that each verb
# the operator uses is granted here and that nothing granted goes unused.
apiVersion: rbac.authorization.k8s.io/v1
kind: ClusterRole
metadata:
  name: cnmpc-fleet-operator
  labels:
    app.kubernetes.io/name: cnmpc-fleet-operator
    app.kubernetes.io/part-of: cnmpc-fleet
rules:
  # kopf watches Fleets; the reconciler GETs one before each pass and the ticker lists them;
  # kopf records the last handled spec in an annotation (patch).
  - apiGroups: ["cnmpc.io"]
    resources: ["fleets"]
    verbs: ["get", "list", "watch", "patch"]
  # The reconciler writes status.controllers and the conditions.
  - apiGroups: ["cnmpc.io"]
    resources: ["fleets/status"]
    verbs: ["patch"]
  # One Deployment per controller: listed to diff, server-side applied (a PATCH that
  # creates a missing object is authorised as "create"), deleted when surplus; kopf watches
  # them to repair drift at once.
  - apiGroups: ["apps"]
    resources: ["deployments"]
    verbs: ["list", "watch", "create", "patch", "delete"]
  # One Service per controller, same life cycle as its Deployment.
  - apiGroups: [""]
    resources: ["services"]
    verbs: ["list", "watch", "create", "patch", "delete"]
  # Pending CNMPC pods are reported as Degraded with the scheduler's message; the adaptive
  # loop (`--adaptive`) lists every pod to sum the CPU requested on each node.
  - apiGroups: [""]
    resources: ["pods"]
    verbs: ["list"]
  # Requests that fit no node's allocatable are refused before any rollout.
  - apiGroups: [""]
    resources: ["nodes"]
    verbs: ["list"]
  # kopf posts warnings and errors as Events on the Fleet.
  - apiGroups: [""]
    resources: ["events"]
    verbs: ["create"]
---
apiVersion: rbac.authorization.k8s.io/v1
kind: ClusterRoleBinding
metadata:
  name: cnmpc-fleet-operator
  labels:
    app.kubernetes.io/name: cnmpc-fleet-operator
    app.kubernetes.io/part-of: cnmpc-fleet
roleRef:
  apiGroup: rbac.authorization.k8s.io
  kind: ClusterRole
  name: cnmpc-fleet-operator
subjects:
  - kind: ServiceAccount
    name: cnmpc-fleet-operator
    namespace: cnmpc-system
