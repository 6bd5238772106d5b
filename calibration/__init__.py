"""Robot-cell calibration on pose lists: averaging, sample poses, hand-eye, cell transform, obstacles.

Modules (frames ``T_a_b`` map b into a; metres, radians, w-first quaternions; see ``docs/calibration.md``):

* ``averaging`` -- rotation mean (largest eigenvector, sign-invariant), position mean, robust variant.
* ``sample_poses`` -- robot stops in a spherical volume element, orientations from a second point.
* ``motion`` -- relative motions between stops and the degenerate-motion check.
* ``handeye`` -- AX = XB (Park-Martin closed form, SE(3) refinement, uncertainty of X).
* ``robot_world`` -- AX = YB: ``T_tool_tracker`` and ``T_base_world`` together (maximum likelihood).
* ``cell`` -- per-stop and averaged tracking-to-cell transform; streaming poses into the cell frame.
* ``evaluation`` -- lattice of evaluation stops, per-axis errors against forward kinematics, histogram.
* ``probe`` / ``obstacles`` / ``sdf`` -- pivot calibration, shapes from probed points, SDFormat export.
* ``pose_io`` -- CSV / JSON pose lists, hand-eye samples and calibration files.
* ``synthetic`` -- simulated runs with known ground truth (tests, benchmarks, planning).
* ``errors`` / ``validation`` / ``uncertainty`` / ``pose_arrays`` / ``gauss_newton`` -- shared pieces.
"""
