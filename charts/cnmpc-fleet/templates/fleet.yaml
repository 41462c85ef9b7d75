{{- if .Values.fleet.create }}
apiVersion: cnmpc.io/v1alpha1
kind: Fleet
metadata:
  name: {{ .Values.fleet.name }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet
    app.kubernetes.io/component: fleet
spec:
  {{- toYaml .Values.fleet.spec | nindent 2 }}
{{- end }}
