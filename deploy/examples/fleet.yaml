# Rendered from charts/cnmpc-fleet by `make deploy`. Do not edit by hand.
# An example Fleet with the model's defaults (`kubectl explain fleet.spec` describes every field).
apiVersion: cnmpc.io/v1alpha1
kind: Fleet
metadata:
  namespace: fleets
  name: demo
  labels:
    app.kubernetes.io/part-of: cnmpc-fleet
    app.kubernetes.io/instance: demo
    app.kubernetes.io/managed-by: Helm
    helm.sh/chart: cnmpc-fleet-0.1.0
    app.kubernetes.io/name: cnmpc-fleet
    app.kubernetes.io/component: fleet
spec:
  adaptive:
    cpuStep: 0.5
    enabled: false
    release: 0.25
    releaseWindow: 30
    threshold: 0.6
    window: 3
  agentMax: 7
  agents: 10
  failsafe:
    descentRate: 0.5
    holdAfter: 0.5
    landAfter: 3
    maxCommandAge: 0.3
  image: cnmpc-fleet:0.1.0
  nmpc:
    horizon: 20
    inputBounds:
      pitchMax: 0.4
      rollMax: 0.4
      thrustMax: 16
      thrustMin: 4
      yawRateMax: 1
    maxIterations: 100
    model:
      drag:
      - 0.1
      - 0.1
      - 0.2
      pitchGain: 1
      pitchTimeConstant: 0.15
      rollGain: 1
      rollTimeConstant: 0.15
    rSafe: 0.8
    samplingTime: 0.1
    solver: sqp-corridor
    timeBudget: 0.08
    weights:
      Qdu:
      - 5
      - 5
      - 1
      Qu:
      - 2
      - 2
      - 0.5
      Qx:
      - 4
      - 4
      - 6
      - 1
      - 1
      - 1
      - 0.2
      - 0.2
  pods:
    discovery: service
    httpPort: 18000
    network: host
    nodeSelector: ''
  replicas: 1
  resources:
    cpuCap: 16
    cpuMax: 1
    cpuMin: 0.25
    cpuPerAgent: 0.05
    horizonFactor: 0.5
    memCap: 32768
    memMax: 256
    memMin: 128
    memPerAgent: 16
