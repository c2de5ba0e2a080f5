"""The simulated world around seeme_node, without ROS: a synthetic episode prepared for publishing and its frame
clock (``world``), the headset's camera (``headset``: the depth-shaded images) and the EgoHMR-style interactee
estimator (``interactee``: what it reports per frame, in which frame). ``ros/demo_nodes.py`` publishes these as ROS
topics; ``ros/demo_session.py`` runs a whole session (``seeme-demo``, ``seeme-bench``).
"""
