# Rendered from charts/cnmpc-fleet by `make deploy`. Do not edit by hand.
# The operator, one pod on the system node. The Fleet CRD must exist first: `kubectl apply -f
# deploy/crds/`.
apiVersion: apps/v1
kind: Deployment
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
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: cnmpc-fleet-operator
      app.kubernetes.io/instance: demo
  template:
    metadata:
      labels:
        app.kubernetes.io/part-of: cnmpc-fleet
        app.kubernetes.io/instance: demo
        app.kubernetes.io/managed-by: Helm
        helm.sh/chart: cnmpc-fleet-0.1.0
        app.kubernetes.io/name: cnmpc-fleet-operator
        app.kubernetes.io/component: operator
    spec:
      serviceAccountName: demo-operator
      nodeSelector:
        cnmpc-fleet.io/role: system
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
      - name: operator
        image: cnmpc-fleet:0.1.0
        imagePullPolicy: IfNotPresent
        args:
        - operator
        - --health
        - 0.0.0.0:8080
        - --metrics
        - 0.0.0.0:9090
        ports:
        - name: health
          containerPort: 8080
        - name: http-metrics
          containerPort: 9090
        livenessProbe:
          httpGet:
            path: /healthz
            port: health
          periodSeconds: 10
        resources:
          limits:
            cpu: 500m
            memory: 256Mi
          requests:
            cpu: 100m
            memory: 128Mi
        securityContext:
          allowPrivilegeEscalation: false
          readOnlyRootFilesystem: true
          capabilities:
            drop:
            - ALL
