# The mission planner of the example Fleet `demo`: reads the Fleet (its status carries the
# operator's assignment) and sets spec.agents. One pod on the system node.
apiVersion: v1
kind: ServiceAccount
metadata:
  name: demo-planner
  namespace: default
  labels:
    app.kubernetes.io/name: cnmpc-fleet-planner
    app.kubernetes.io/instance: demo
    app.kubernetes.io/component: planner
    app.kubernetes.io/part-of: cnmpc-fleet
---
# Least privilege: the planner GETs its Fleet each loop and merge-patches spec.agents.
apiVersion: rbac.authorization.k8s.io/v1
kind: Role
metadata:
  name: demo-planner
  namespace: default
  labels:
    app.kubernetes.io/name: cnmpc-fleet-planner
    app.kubernetes.io/part-of: cnmpc-fleet
rules:
  - apiGroups: ["cnmpc.io"]
    resources: ["fleets"]
    resourceNames: ["demo"]
    verbs: ["get", "patch"]
---
apiVersion: rbac.authorization.k8s.io/v1
kind: RoleBinding
metadata:
  name: demo-planner
  namespace: default
  labels:
    app.kubernetes.io/name: cnmpc-fleet-planner
    app.kubernetes.io/part-of: cnmpc-fleet
roleRef:
  apiGroup: rbac.authorization.k8s.io
  kind: Role
  name: demo-planner
subjects:
  - kind: ServiceAccount
    name: demo-planner
    namespace: default
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: demo-planner
  namespace: default
  labels:
    app.kubernetes.io/name: cnmpc-fleet-planner
    app.kubernetes.io/instance: demo
    app.kubernetes.io/component: planner
    app.kubernetes.io/part-of: cnmpc-fleet
spec:
  replicas: 1  # two planners would both publish references
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: cnmpc-fleet-planner
      app.kubernetes.io/instance: demo
  template:
    metadata:
      labels:
        app.kubernetes.io/name: cnmpc-fleet-planner
        app.kubernetes.io/instance: demo
        app.kubernetes.io/component: planner
        app.kubernetes.io/part-of: cnmpc-fleet
    spec:
      serviceAccountName: demo-planner
      nodeSelector:
        cnmpc-fleet.io/role: system
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: planner
          image: cnmpc-fleet:0.1.0
          args: ["planner", "--fleet", "demo", "--namespace", "default"]
          env:
            # the Fleet's Fast DDS discovery server (deploy/discovery/)
            - {name: ROS_DISCOVERY_SERVER, value: "demo-discovery.default.svc:11811"}
          resources:
            requests: {cpu: 100m, memory: 128Mi}
            limits: {cpu: 500m, memory: 256Mi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: ["ALL"]}
