"""Seeded synthetic two-person social interactions in furnished rooms (the training data of the shipped model).

``generate_episode(seed, cfg)`` builds one episode: a random room (``rooms.py``), two people of random size and style
(``motion.py``) and one or two scenario phases among approach (possibly around furniture), standing conversation with
turn-taking, walking side by side, sitting (seated pairs, sit-down / stand-up) and hand-over. Which person wears the
headset is drawn per episode. The wearer's body depends on the interactee's and on the room through the scenario
geometry (distance and mutual facing, seats, paths around furniture), gaze (head turned to the other's head),
turn-taking (the talker gestures, the listener nods with still arms) and contact (hand-over wrists meet).

Everything is generated in a room frame (z up, floor at z = 0) and moved into the world by a random rotation about z
and translation (floor at ``floor_z``). Same seed and config give identical arrays. ``noisy_interactee`` simulates an
EgoHMR-style estimate of the interactee as seen from the headset.

The package: ``config`` (settings, scenario and split names, seed splits), ``tracks`` (one person's motion),
``scenarios`` (the scenario families on two tracks), ``episodes`` (``generate_episode`` and ``Episode``) and
``interactee_noise`` (``noisy_interactee``, used on its own by evaluation and the demo). This module re-exports their
public names, so ``from seeme_ros.data.synthetic import ...`` is the one import consumers need.
"""

from seeme_ros.data.synthetic.config import (
    SCENARIOS,
    SPLITS,
    InteracteeNoise,
    ScenarioWeights,
    SplitRanges,
    SyntheticConfig,
    default_config,
    split_seeds,
)
from seeme_ros.data.synthetic.episodes import (
    CONTACT_HEIGHT_M,
    CONTACT_SPEED_MPS,
    TALK_INTERACTEE,
    TALK_NONE,
    TALK_WEARER,
    Episode,
    generate_episode,
)
from seeme_ros.data.synthetic.interactee_noise import noisy_interactee
from seeme_ros.data.synthetic.scenarios import Segment
from seeme_ros.data.synthetic.tracks import Track

__all__ = [
    "CONTACT_HEIGHT_M", "CONTACT_SPEED_MPS", "SCENARIOS", "SPLITS", "TALK_INTERACTEE", "TALK_NONE", "TALK_WEARER",
    "Episode", "InteracteeNoise", "ScenarioWeights", "Segment", "SplitRanges", "SyntheticConfig", "Track",
    "default_config", "generate_episode", "noisy_interactee", "split_seeds",
]  # fmt: skip
