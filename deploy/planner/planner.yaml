# Rendered from charts/cnmpc-fleet by `make deploy`. Do not edit by hand.
# The mission planner of the example Fleet: get and patch on that Fleet only.
apiVersion: v1
kind: ServiceAccount
metadata:
  namespace: fleets
  name: demo-planner
  labels:
    app.kubernetes.io/part-of: cnmpc-fleet
    app.kubernetes.io/instance: demo
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: cnmpc-fleet-0.1.0
    app.kubernetes.io/name: cnmpc-fleet-planner
    app.kubernetes.io/component: planner
---
apiVersion: rbac.authorization.k8s.io/v1
kind: Role
metadata:
  namespace: fleets
  name: demo-planner
  labels:
    app.kubernetes.io/part-of: cnmpc-fleet
    app.kubernetes.io/instance: demo
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: cnmpc-fleet-0.1.0
    app.kubernetes.io/name: cnmpc-fleet-planner
    app.kubernetes.io/component: planner
rules:
- apiGroups:
  - cnmpc.io
  resources:
  - fleets
  resourceNames:
  - demo
  verbs:
  - get
  - patch
---
apiVersion: rbac.authorization.k8s.io/v1
kind: RoleBinding
metadata:
  namespace: fleets
  name: demo-planner
  labels:
    app.kubernetes.io/part-of: cnmpc-fleet
    app.kubernetes.io/instance: demo
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: cnmpc-fleet-0.1.0
    app.kubernetes.io/name: cnmpc-fleet-planner
    app.kubernetes.io/component: planner
roleRef:
  apiGroup: rbac.authorization.k8s.io
  kind: Role
  name: demo-planner
subjects:
- kind: ServiceAccount
  name: demo-planner
  namespace: fleets
---
apiVersion: apps/v1
kind: Deployment
metadata:
  namespace: fleets
  name: demo-planner
  labels:
    app.kubernetes.io/part-of: cnmpc-fleet
    app.kubernetes.io/instance: demo
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: cnmpc-fleet-0.1.0
    app.kubernetes.io/name: cnmpc-fleet-planner
    app.kubernetes.io/component: planner
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: cnmpc-fleet-planner
      app.kubernetes.io/instance: demo
  template:
    metadata:
      labels:
        app.kubernetes.io/part-of: cnmpc-fleet
        app.kubernetes.io/instance: demo
        app.kubernetes.io/managed-by: Helm
        helm.sh/chart: cnmpc-fleet-0.1.0
        app.kubernetes.io/name: cnmpc-fleet-planner
        app.kubernetes.io/component: planner
    spec:
      serviceAccountName: demo-planner
      hostNetwork: true
      dnsPolicy: ClusterFirstWithHostNet
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
      - name: planner
        image: cnmpc-fleet:0.1.0
        imagePullPolicy: IfNotPresent
        args:
        - planner
        - --fleet
        - demo
        - --namespace
        - fleets
        - --altitude
        - '1'
        - --cross-every
        - '0'
        - --http
        - 0.0.0.0:8080
        ports:
        - name: http-metrics
          containerPort: 8080
        livenessProbe:
          httpGet:
            path: /healthz
            port: http-metrics
          periodSeconds: 10
        env:
        - name: ROS_DISCOVERY_SERVER
          value: demo-discovery.fleets.svc:11811
        - name: FASTDDS_BUILTIN_TRANSPORTS
          value: UDPv4
        resources:
          limits:
            cpu: 500m
            memory: 256Mi
          requests:
            cpu: 100m
            memory: 128Mi
        volumeMounts:
        - name: tmp
          mountPath: /tmp
        securityContext:
          allowPrivilegeEscalation: false
          readOnlyRootFilesystem: true
          capabilities:
            drop:
            - ALL
      volumes:
      - name: tmp
        emptyDir:
          sizeLimit: 64Mi
