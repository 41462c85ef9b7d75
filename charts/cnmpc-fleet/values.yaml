# The chart's settings, written by hand. values.schema.json (generated from the spec model by
# `make crd`) checks every value; fleet.spec is a Fleet spec (docs/architecture.md), its
# defaults the model's (a test keeps them equal). Numbers may be given as `--set` strings
# (`--set fleet.spec.nmpc.samplingTime=0.2`): the chart types them.
image:
  repository: cnmpc-fleet
  tag: 0.1.0
  pullPolicy: IfNotPresent

# The pods below share the node's network, like the CNMPC pods with the Fleet's
# pods.network: host (ROS 2 DDS between processes of one host; docs/architecture.md).
hostNetwork: true

# Every nodeSelector/tolerations below is empty by default: any node. The local cluster's
# real node takes only pods that select and tolerate cnmpc-fleet.io/node=real
# (deploy/local-cluster/values-local.yaml).
operator:
  # Namespaces the operator watches for Fleets; empty: all namespaces.
  watchNamespaces: []
  # Port of /healthz (a node port on the host network).
  healthPort: 17900
  # Adapt CNMPC CPU to measured solve times for Fleets with spec.adaptive.enabled (subscribes
  # to /fleet/controller_status over ROS 2; operator/fleet_operator/adaptive.py).
  adaptive: false
  resources:
    requests: {cpu: 100m, memory: 128Mi}
    limits: {cpu: 500m, memory: 256Mi}
  nodeSelector: {}
  tolerations: []

proxy:
  # The UDP proxy the agents talk to (one per release, for fleet.name).
  enabled: true
  nodePort: 30900
  # Proxy processes sharing the UDP port, each agent steered to one by its id; raise it (and
  # the CPU below) past ~70 agents at 50 Hz.
  workers: 1
  # A second proxy process in the same pod (`--standby`, one worker only): warm, with every
  # assigned agent's ROS endpoints open, it takes the UDP port over the moment the active
  # container dies, and the agents lose commands for ~30 ms instead of a container restart
  # (which grounds them: they hold after failsafe.holdAfter). Costs a second process.
  standby: false
  # An existing Secret with the link key under `link.key`; empty: the chart creates
  # <release>-link-key with 32 random bytes as 64 hex digits and keeps it across upgrades.
  linkKeySecret: ""
  # Create <fleet.name>-command-key (the key the controllers sign their commands with, which
  # the operator gives every CNMPC pod) with 32 random bytes, kept across upgrades; false: you
  # create that Secret yourself, so `helm template` renders the same manifests every time.
  createCommandKey: true
  resources:
    requests: {cpu: 500m, memory: 128Mi}
    limits: {cpu: "1", memory: 256Mi}
  nodeSelector: {}
  tolerations: []

discovery:
  # The Fast DDS discovery server <fleet.name>-discovery (Deployment and UDP Service); every
  # ROS pod of the release (proxy, planner, operator) gets ROS_DISCOVERY_SERVER=<host>:<port>,
  # and so do the CNMPC pods of the Fleet the chart creates (its spec.pods.discovery).
  enabled: true
  port: 11811
  # Where the pods reach the server; empty: its Service, <fleet.name>-discovery.<namespace>.svc.
  # Set a node's IP where no Service name resolves and the server runs on that node's host
  # network (the local cluster: deploy/local-cluster/values-local.yaml).
  host: ""
  resources:
    requests: {cpu: 50m, memory: 64Mi}
    limits: {cpu: 500m, memory: 256Mi}
  nodeSelector: {}
  tolerations: []

planner:
  # The mission planner of fleet.name: /fleet/mission/* in, references and the assignment out.
  enabled: true
  # Hover height after take-off [m].
  altitude: 1.0
  # Airborne, neighbours in a grid row swap places every crossEvery seconds, rows taking
  # turns, so agents really move and cross; 0: hover at the take-off points.
  crossEvery: 0
  resources:
    requests: {cpu: 100m, memory: 128Mi}
    limits: {cpu: 500m, memory: 256Mi}
  nodeSelector: {}
  tolerations: []

# The `helm test` pod: checks that the operator and the proxy answer their health probes.
testHook:
  nodeSelector: {}
  tolerations: []

fleet:
  # Create the Fleet resource in the release namespace (else apply your own).
  create: false
  name: demo
  spec:
    # Number of cloud-controlled agents, numbered 1..agents [agents]. The initial count: once
    # the Fleet exists the mission planner or `kubectl scale fleet` owns it, and an upgrade
    # keeps the live count (no server-side-apply conflict with their field manager).
    agents: 10
    # Largest number of agents one CNMPC may control [agents]
    agentMax: 7
    # Pods per CNMPC Deployment [pods]
    replicas: 1
    # Container image of the CNMPC pods
    image: 'cnmpc-fleet:0.1.0'
    # CNMPC arguments (horizon, rate, cost, bounds)
    nmpc:
      # Prediction horizon [steps]
      horizon: 20
      # Controller period and model discretisation step [s]
      samplingTime: 0.1
      # Minimum centre-to-centre distance between any two agents [m]
      rSafe: 0.8
      # Cost weights (paper Eq. 6)
      weights:
        # Qx: state-error weights for (px, py, pz, vx, vy, vz, roll, pitch)
        Qx: [4.0, 4.0, 6.0, 1.0, 1.0, 1.0, 0.2, 0.2]
        # Qdu: input-rate weights for (roll, pitch, thrust), including the step from the last applied input
        Qdu: [5.0, 5.0, 1.0]
        # Qu: weights on the input's deviation from hover for (roll, pitch, thrust)
        Qu: [2.0, 2.0, 0.5]
      # Input bounds (paper Eq. 8c)
      inputBounds:
        # Largest commanded roll magnitude [rad]
        rollMax: 0.4
        # Largest commanded pitch magnitude [rad]
        pitchMax: 0.4
        # Largest commanded yaw-rate magnitude [rad/s]
        yawRateMax: 1.0
        # Smallest mass-normalised thrust [m/s^2]
        thrustMin: 4.0
        # Largest mass-normalised thrust [m/s^2]
        thrustMax: 16.0
      # Prediction-model parameters
      model:
        # K_phi: steady-state gain from commanded to actual roll
        rollGain: 1.0
        # alpha_phi: roll time constant [s]
        rollTimeConstant: 0.15
        # K_theta: steady-state gain from commanded to actual pitch
        pitchGain: 1.0
        # alpha_theta: pitch time constant [s]
        pitchTimeConstant: 0.15
        # A: linear drag coefficients (x, y, z) [1/s]
        drag: [0.1, 0.1, 0.2]
      # Optimisation method used by every CNMPC
      solver: sqp-corridor
      # Iteration cap of one solve [iterations]
      maxIterations: 100
      # Deadline of one solve; on a miss the safe fallback is published [s]
      timeBudget: 0.08
    # Resource model of one CNMPC (paper Eq. 1-2)
    resources:
      # a (paper): CPU added per extra agent, before the 1/(1-N) scaling [cores]
      cpuPerAgent: 0.05
      # b (paper): memory added per extra agent, before the 1/(1-N) scaling [MiB]
      memPerAgent: 16.0
      # N (paper): load factor of the NMPC horizon and rate, 0 <= N < 1
      horizonFactor: 0.5
      # CPU^n_min: request of a one-agent CNMPC [cores]
      cpuMin: 0.25
      # CPU^n_max: limit of a one-agent CNMPC [cores]
      cpuMax: 1.0
      # M^n_min: memory request of a one-agent CNMPC [MiB]
      memMin: 128.0
      # M^n_max: memory limit of a one-agent CNMPC [MiB]
      memMax: 256.0
      # Ceiling on any CNMPC's CPU request and limit [cores]
      cpuCap: 16.0
      # Ceiling on any CNMPC's memory request and limit [MiB]
      memCap: 32768.0
    # Onboard failsafe timings
    failsafe:
      # Hold position when no valid command arrived for this long [s]
      holdAfter: 0.5
      # Descend and land when no valid command arrived for this long [s]
      landAfter: 3.0
      # Vertical speed of a failsafe landing [m/s]
      descentRate: 0.5
      # A command answering odometry older than this is not valid (a dead uplink holds too) [s]
      maxCommandAge: 0.3
    # Adaptive scheduling from measured solve times (beyond the paper)
    adaptive:
      # Adapt each CNMPC's CPU (or agentMax) to its measured solve-time p95
      enabled: false
      # Solve-time p95 above this fraction of samplingTime counts as overloaded
      threshold: 0.6
      # Solve-time p95 below this fraction of samplingTime counts as idle
      release: 0.25
      # Seconds overloaded before the operator acts, and between two of its actions [s]
      window: 3.0
      # Seconds idle before a raise is given back [s]
      releaseWindow: 30.0
      # CPU added to an overloaded CNMPC's limit (and request) per decision [cores]
      cpuStep: 0.5
    # Network, probe port and placement of the CNMPC pods
    pods:
      # host: the node's network, probes of cnmpc-k on httpPort + 2k (+1); pod: a CNI network
      network: host
      # Base TCP port of the CNMPC probes and metrics [port]
      httpPort: 18000
      # Nodes for the pods, label=value[,...], also tolerated as NoSchedule taints; empty: any
      nodeSelector: ''
      # DDS discovery: service (the Fleet's discovery server) or loopback (one node, no DNS)
      discovery: service
