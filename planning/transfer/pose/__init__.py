"""The Pose Planner (thesis ch. 2): pushes, the pose vector equation, an exact checker.

* :mod:`~planning.transfer.pose.pushes` -- linear normal pushes (§2.2);
* :mod:`~planning.transfer.pose.lp` -- the pose vector equation and its programs (§2.3, §2.5);
* :mod:`~planning.transfer.pose.planner` -- :func:`plan_pose` (§2.2.4, §2.3);
* :mod:`~planning.transfer.pose.simulate` -- an independent simulator of the pushes.
"""
