"""The live estimator's core, without ROS: typed stages that the node, the demo and the offline evaluation share.

- ``settings``: the one settings schema (node parameters, stream settings, evaluation and demo sampling defaults);
  defaults in config/seeme_node.yaml.
- ``inputs``: pose and body timelines, resampling to frame stamps, the optical -> body -> camera -> world map.
- ``selection``: which interactee is engaged.
- ``scene``: cloud preparation (voxel downsampling) and per-window cropping.
- ``ledger``: what was published, blending between windows, the between-frames 'latest' claims.
- ``worker``: the window thread and the estimator call it makes.
- ``stream``: ``WindowStream``, the orchestrator (``step`` / ``push_*`` / ``run``).
"""
