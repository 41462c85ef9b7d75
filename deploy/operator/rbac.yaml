# Rendered from charts/cnmpc-fleet by `make deploy`. Do not edit by hand.
# Least privilege: exactly what the operator calls (a test checks it against the apiserver's audit
# log).
apiVersion: rbac.authorization.k8s.io/v1
kind: ClusterRole
metadata:
  name: demo-operator
  labels:
    app.kubernetes.io/part-of: cnmpc-fleet
    app.kubernetes.io/instance: demo
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: cnmpc-fleet-0.1.0
    app.kubernetes.io/name: cnmpc-fleet-operator
    app.kubernetes.io/component: operator
rules:
- apiGroups:
  - cnmpc.io
  resources:
  - fleets
  verbs:
  - get
  - list
  - watch
  - patch
- apiGroups:
  - cnmpc.io
  resources:
  - fleets/status
  verbs:
  - patch
- apiGroups:
  - apps
  resources:
  - deployments
  verbs:
  - list
  - watch
  - create
  - patch
  - delete
- apiGroups:
  - ''
  resources:
  - services
  verbs:
  - list
  - watch
  - create
  - patch
  - delete
- apiGroups:
  - ''
  resources:
  - pods
  verbs:
  - list
- apiGroups:
  - ''
  resources:
  - nodes
  verbs:
  - list
- apiGroups:
  - ''
  resources:
  - events
  verbs:
  - create
---
apiVersion: rbac.authorization.k8s.io/v1
kind: ClusterRoleBinding
metadata:
  name: demo-operator
  labels:
    app.kubernetes.io/part-of: cnmpc-fleet
    app.kubernetes.io/instance: demo
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: cnmpc-fleet-0.1.0
    app.kubernetes.io/name: cnmpc-fleet-operator
    app.kubernetes.io/component: operator
roleRef:
  apiGroup: rbac.authorization.k8s.io
  kind: ClusterRole
  name: demo-operator
subjects:
- kind: ServiceAccount
  name: demo-operator
  namespace: fleets
