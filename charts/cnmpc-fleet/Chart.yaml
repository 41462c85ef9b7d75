apiVersion: v2
name: cnmpc-fleet
description: >-
  Cloud scheduling of centralized NMPC for UAV swarms: the Fleet CRD, the operator that runs
  one CNMPC per controller, the UDP proxy the robots talk to, and optionally a Fleet.
type: application
version: 0.1.0
appVersion: "0.1.0"
keywords: [uav, nmpc, ros2, operator]
