"""Robot side of SuperQ-GRASP: stream hand poses to the grasp service, run the chosen grasp.

- ``client`` / ``aio_client``: sync and asyncio ``superq.v1.GraspPlanner`` clients (upload or
  name the object, stream poses, answers matched by ``seq``, reconnect with backoff);
- ``connection``: address, TLS, token, deadlines, backoff (``SQ_ROBOT_*`` environment);
- ``frames``: world (odom/vision), body, hand, grasp and object frames and their conversions;
- ``spot``: a grasp -> the Spot ``RobotCommand`` sequence, and ``SpotRobot`` for a real robot;
- ``safety``: reachability checks and the pick among the k nearest;
- ``sim``: a simulated arm that consumes the same protos; ``loop``: the whole loop;
- ``cli``: ``sqgrasp robot``.
"""
