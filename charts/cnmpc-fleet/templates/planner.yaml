{{- if .Values.planner.enabled }}
{{- $name := printf "%s-planner" .Release.Name }}
apiVersion: v1
kind: ServiceAccount
metadata:
  name: {{ $name }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet-planner
    app.kubernetes.io/component: planner
---
# The rules of deploy/planner/planner.yaml: get and patch this release's Fleet only.
apiVersion: rbac.authorization.k8s.io/v1
kind: Role
metadata:
  name: {{ $name }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet-planner
    app.kubernetes.io/component: planner
rules:
  - apiGroups: ["cnmpc.io"]
    resources: ["fleets"]
    resourceNames: [{{ .Values.fleet.name | quote }}]
    verbs: ["get", "patch"]
---
apiVersion: rbac.authorization.k8s.io/v1
kind: RoleBinding
metadata:
  name: {{ $name }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet-planner
    app.kubernetes.io/component: planner
roleRef:
  apiGroup: rbac.authorization.k8s.io
  kind: Role
  name: {{ $name }}
subjects:
  - kind: ServiceAccount
    name: {{ $name }}
    namespace: {{ .Release.Namespace }}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: {{ $name }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet-planner
    app.kubernetes.io/component: planner
spec:
  replicas: 1  # two planners would both publish references
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: cnmpc-fleet-planner
      app.kubernetes.io/instance: {{ .Release.Name }}
  template:
    metadata:
      labels:
        {{- include "cnmpc-fleet.labels" . | nindent 8 }}
        app.kubernetes.io/name: cnmpc-fleet-planner
        app.kubernetes.io/component: planner
    spec:
      serviceAccountName: {{ $name }}
      {{- include "cnmpc-fleet.podPlacement" .Values.planner | nindent 6 }}
      {{- include "cnmpc-fleet.podNetwork" $ | nindent 6 }}
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: planner
          image: {{ include "cnmpc-fleet.image" . }}
          imagePullPolicy: {{ .Values.image.pullPolicy }}
          args:
            - planner
            - --fleet
            - {{ .Values.fleet.name | quote }}
            - --namespace
            - {{ .Release.Namespace }}
            - --altitude
            - {{ .Values.planner.altitude | quote }}
            - --cross-every
            - {{ .Values.planner.crossEvery | quote }}
            - --http
            - 0.0.0.0:8080
          ports:
            - name: http-metrics
              containerPort: 8080
          livenessProbe:
            httpGet: {path: /healthz, port: http-metrics}
            periodSeconds: 10
          {{- if .Values.discovery.enabled }}
          env:
            {{- include "cnmpc-fleet.discoveryEnv" . | nindent 12 }}
          {{- end }}
          resources:
            {{- toYaml .Values.planner.resources | nindent 12 }}
          volumeMounts:
            - {name: tmp, mountPath: /tmp}  # HOME, ROS_HOME: the root filesystem is read-only
          securityContext:
            {{- include "cnmpc-fleet.containerSecurity" . | nindent 12 }}
      volumes:
        - name: tmp
          emptyDir: {sizeLimit: 64Mi}
{{- end }}
