# One body seen by the headset (the interactee), as an EgoHMR-style estimator publishes it.
std_msgs/Header header        # stamp: capture time of the image the body was estimated from; frame_id: frame of smpl
string body_id                # tracker id; may change over time
SmplParams smpl               # the body; smpl.header mirrors header
float32 confidence            # 0..1; NaN when unknown
float32[] vertices            # optional mesh vertices, V*3, metres, in header.frame_id; empty when not sent
