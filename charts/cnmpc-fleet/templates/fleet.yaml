{{- if .Values.fleet.create }}
apiVersion: cnmpc.io/v1alpha1
kind: Fleet
metadata:
  name: {{ .Values.fleet.name }}
  labels:
    {{- include "cnmpc-fleet.labels" . | nindent 4 }}
    app.kubernetes.io/name: cnmpc-fleet
    app.kubernetes.io/component: fleet
{{- /* Typed, so `--set` decimals are numbers; once the Fleet exists its spec.agents belongs
to whoever scales it (the planner, `kubectl scale`): an upgrade keeps the live count, so its
server-side apply never conflicts with their field manager. */}}
{{- $spec := include "cnmpc-fleet.typed" .Values.fleet.spec | fromYaml }}
{{- $live := lookup "cnmpc.io/v1alpha1" "Fleet" .Release.Namespace .Values.fleet.name }}
{{- if and $live $live.spec }}
{{- $_ := set $spec "agents" $live.spec.agents }}
{{- end }}
{{- /* The CNMPC pods meet the chart's discovery server at the address the other pods use,
when that is not what `service` names (<fleet>-discovery.<namespace>.svc:11811). */}}
{{- $server := include "cnmpc-fleet.discoveryServer" . }}
{{- $byService := printf "%s-discovery.%s.svc:11811" .Values.fleet.name .Release.Namespace }}
{{- if and .Values.discovery.enabled (eq $spec.pods.discovery "service") (ne $server $byService) }}
{{- $_ := set $spec.pods "discovery" $server }}
{{- end }}
spec:
  {{- toYaml $spec | nindent 2 }}
{{- end }}
