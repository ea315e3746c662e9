//! A fast simulator mirroring SimplerEnv's four WidowX Bridge tasks: assets, physics, kinematics, renderer, tasks, metrics, experts.
