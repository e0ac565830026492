"""The core imports and runs with rclpy (and every ROS message package) blocked."""

import subprocess
import sys
import textwrap


def test_core_runs_with_rclpy_blocked():
    code = textwrap.dedent(
        """
        import sys
        for name in ("rclpy", "geometry_msgs", "std_msgs", "std_srvs", "diagnostic_msgs", "rosidl_runtime_py"):
            sys.modules[name] = None  # import of these now raises ImportError
        import numpy as np
        import tissue_sim_ros.core as core
        from tissue_sim_ros.core import distributed, reference, transfer, paramfile, data, protocols
        t = np.linspace(0, 1, 101)
        r = core.simulate(core.preset("wiechert-nonlinear"), core.parameter_set_named("takacs-nonlinear"), t, 4e-3 * t)
        assert r.force_N[-1] > 0.1
        assert not any(m == "rclpy" or m.startswith("rclpy.") for m in sys.modules if sys.modules[m] is not None)
        print("ok")
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("ok")
