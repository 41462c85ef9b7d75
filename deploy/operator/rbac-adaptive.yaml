# Only for `fleet operator --adaptive` (docs/architecture.md, "Adaptive scheduling"): the
# adaptive loop raises an overloaded CNMPC's CPU in place through the pods' resize
# subresource (Kubernetes >= 1.33). Apply it next to rbac.yaml when you enable adaptation.
apiVersion: rbac.authorization.k8s.io/v1
kind: ClusterRole
metadata:
  name: cnmpc-fleet-operator-adaptive
  labels:
    app.kubernetes.io/name: cnmpc-fleet-operator
    app.kubernetes.io/part-of: cnmpc-fleet
rules:
  - apiGroups: [""]
    resources: ["pods/resize"]
    verbs: ["patch"]
---
apiVersion: rbac.authorization.k8s.io/v1
kind: ClusterRoleBinding
metadata:
  name: cnmpc-fleet-operator-adaptive
  labels:
    app.kubernetes.io/name: cnmpc-fleet-operator
    app.kubernetes.io/part-of: cnmpc-fleet
roleRef:
  apiGroup: rbac.authorization.k8s.io
  kind: ClusterRole
  name: cnmpc-fleet-operator-adaptive
subjects:
  - kind: ServiceAccount
    name: cnmpc-fleet-operator
    namespace: cnmpc-system
