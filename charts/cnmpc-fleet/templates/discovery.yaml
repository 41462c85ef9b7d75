{{- if .Values.discovery.enabled }}
{{- $name := printf "%s-discovery" .Values.fleet.name }}
# The Fleet's Fast DDS discovery server (deploy/discovery/discovery.yaml); named after the
# Fleet, as the operator's CNMPC pods expect.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: {{ $name }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet-discovery
    app.kubernetes.io/component: discovery
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: cnmpc-fleet-discovery
      app.kubernetes.io/instance: {{ .Release.Name }}
  template:
    metadata:
      labels:
        {{- include "cnmpc-fleet.labels" . | nindent 8 }}
        app.kubernetes.io/name: cnmpc-fleet-discovery
        app.kubernetes.io/component: discovery
    spec:
      {{- include "cnmpc-fleet.podPlacement" .Values.discovery | nindent 6 }}
      {{- include "cnmpc-fleet.podNetwork" $ | nindent 6 }}
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: discovery
          image: {{ include "cnmpc-fleet.image" . }}
          imagePullPolicy: {{ .Values.image.pullPolicy }}
          args:
            - discovery-server
            - --listen
            - {{ printf "0.0.0.0:%d" (int .Values.discovery.port) | quote }}
          ports:
            - {name: discovery, containerPort: {{ .Values.discovery.port }}, protocol: UDP}
          resources:
            {{- toYaml .Values.discovery.resources | nindent 12 }}
          securityContext:
            {{- include "cnmpc-fleet.containerSecurity" . | nindent 12 }}
---
apiVersion: v1
kind: Service
metadata:
  name: {{ $name }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet-discovery
    app.kubernetes.io/component: discovery
spec:
  selector:
    app.kubernetes.io/name: cnmpc-fleet-discovery
    app.kubernetes.io/instance: {{ .Release.Name }}
  ports:
    - {name: discovery, port: {{ .Values.discovery.port }}, targetPort: discovery, protocol: UDP}
{{- end }}
