"""ament_python package files: package.xml format 3 with real dependencies, resource marker,
config installed, executables declared."""

import ast
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_package_xml():
    root = ET.parse(ROOT / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "tissue_sim_ros"
    deps = {e.text for e in root if e.tag.endswith("depend")}
    for d in ("rclpy", "geometry_msgs", "std_msgs", "std_srvs", "diagnostic_msgs", "python3-numpy", "python3-scipy"):
        assert d in deps
    assert root.find("export/build_type").text == "ament_python"


def test_setup_installs_marker_package_xml_and_config():
    src = (ROOT / "setup.py").read_text()
    tree = ast.parse(src)
    assert "share/ament_index/resource_index/packages" in src
    assert (ROOT / "resource" / "tissue_sim_ros").exists()
    assert "config/*.yaml" in src and list((ROOT / "config").glob("*.yaml"))
    assert "tissue-sim = tissue_sim_ros.cli:main" in src
    assert isinstance(tree, ast.Module)
    cfg = (ROOT / "setup.cfg").read_text()
    assert "script_dir=$base/lib/tissue_sim_ros" in cfg and "install_scripts=$base/lib/tissue_sim_ros" in cfg


def test_ci_runs_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    assert "bash scripts/test.sh" in readme and "bash scripts/test.sh" in ci
    assert "bash scripts/demo.sh" in readme
