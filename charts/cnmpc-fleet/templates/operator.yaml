apiVersion: v1
kind: ServiceAccount
metadata:
  name: {{ include "cnmpc-fleet.operatorName" . }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet-operator
    app.kubernetes.io/component: operator
---
# The same rules as deploy/operator/rbac.yaml (each explained there; a test keeps them equal).
apiVersion: rbac.authorization.k8s.io/v1
kind: ClusterRole
metadata:
  name: {{ include "cnmpc-fleet.operatorName" . }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet-operator
    app.kubernetes.io/component: operator
rules:
  - apiGroups: ["cnmpc.io"]
    resources: ["fleets"]
    verbs: ["get", "list", "watch", "patch"]
  - apiGroups: ["cnmpc.io"]
    resources: ["fleets/status"]
    verbs: ["patch"]
  - apiGroups: ["apps"]
    resources: ["deployments"]
    verbs: ["list", "watch", "create", "patch", "delete"]
  - apiGroups: [""]
    resources: ["services"]
    verbs: ["list", "watch", "create", "patch", "delete"]
  - apiGroups: [""]
    resources: ["pods"]
    verbs: ["list"]
  {{- if .Values.operator.adaptive }}
  - apiGroups: [""]
    resources: ["pods/resize"]
    verbs: ["patch"]
  {{- end }}
  - apiGroups: [""]
    resources: ["nodes"]
    verbs: ["list"]
  - apiGroups: [""]
    resources: ["events"]
    verbs: ["create"]
---
apiVersion: rbac.authorization.k8s.io/v1
kind: ClusterRoleBinding
metadata:
  name: {{ include "cnmpc-fleet.operatorName" . }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet-operator
    app.kubernetes.io/component: operator
roleRef:
  apiGroup: rbac.authorization.k8s.io
  kind: ClusterRole
  name: {{ include "cnmpc-fleet.operatorName" . }}
subjects:
  - kind: ServiceAccount
    name: {{ include "cnmpc-fleet.operatorName" . }}
    namespace: {{ .Release.Namespace }}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: {{ include "cnmpc-fleet.operatorName" . }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet-operator
    app.kubernetes.io/component: operator
spec:
  replicas: 1
  strategy:
    type: Recreate  # one operator at a time (kopf runs standalone, without peering)
  selector:
    matchLabels:
      app.kubernetes.io/name: cnmpc-fleet-operator
      app.kubernetes.io/instance: {{ .Release.Name }}
  template:
    metadata:
      labels:
        {{- include "cnmpc-fleet.labels" . | nindent 8 }}
        app.kubernetes.io/name: cnmpc-fleet-operator
        app.kubernetes.io/component: operator
    spec:
      serviceAccountName: {{ include "cnmpc-fleet.operatorName" . }}
      {{- include "cnmpc-fleet.podPlacement" .Values.operator | nindent 6 }}
      {{- include "cnmpc-fleet.podNetwork" $ | nindent 6 }}
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: operator
          image: {{ include "cnmpc-fleet.image" . }}
          imagePullPolicy: {{ .Values.image.pullPolicy }}
          args:
            - operator
            - --health
            - 0.0.0.0:{{ .Values.operator.healthPort }}
            - --metrics
            - 0.0.0.0:9090
            {{- if .Values.operator.adaptive }}
            - --adaptive
            {{- end }}
            {{- range .Values.operator.watchNamespaces }}
            - --namespace
            - {{ . }}
            {{- end }}
          ports:
            - name: health
              containerPort: {{ .Values.operator.healthPort }}
            - name: http-metrics
              containerPort: 9090
          # kopf serves /healthz once it has started (tens of seconds on a busy node): ready
          # then, and restarted only when it stops answering for a minute.
          readinessProbe:
            httpGet: {path: /healthz, port: health}
            periodSeconds: 5
          livenessProbe:
            httpGet: {path: /healthz, port: health}
            initialDelaySeconds: 30
            periodSeconds: 10
            failureThreshold: 6
          {{- if .Values.discovery.enabled }}
          env:  # the adaptive loop's ROS participant
            {{- include "cnmpc-fleet.discoveryEnv" . | nindent 12 }}
          {{- end }}
          resources:
            {{- toYaml .Values.operator.resources | nindent 12 }}
          volumeMounts:
            - {name: tmp, mountPath: /tmp}  # HOME, ROS_HOME: the root filesystem is read-only
          securityContext:
            {{- include "cnmpc-fleet.containerSecurity" . | nindent 12 }}
      volumes:
        - name: tmp
          emptyDir: {sizeLimit: 64Mi}
