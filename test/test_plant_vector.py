"""The plant nodes with n outputs and r inputs: plant_hw's driver shapes, plant_sim's sizes."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from conftest import ROOT, ros_env

pytestmark = pytest.mark.ros

PLANT_SIM = str(ROOT / ".venv" / "lib" / "neuro_mrac" / "plant_sim")


class VectorDriver:
    """A driver of a 2-output, 2-input device: it records what it is given."""

    n_read = 2

    def open(self, params: dict) -> None:
        self.written: list[np.ndarray] = []
        self.safe = 0

    def read(self) -> np.ndarray:
        return np.arange(self.n_read, dtype=float) + 0.5

    def write(self, u: np.ndarray) -> None:
        self.written.append(np.array(u))

    def write_safe(self) -> None:
        self.safe += 1

    def close(self) -> None:
        pass


class WideDriver(VectorDriver):
    """Reads 3 values where the plant has 2 outputs."""

    n_read = 3


@pytest.fixture
def plant_hw(domain, monkeypatch):
    """A plant_hw node of this process (not spun), started with n = r = 2."""
    import rclpy

    from neuro_mrac.nodes.plant_hw import PlantHwNode
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    made = []

    def build(driver: str):
        rclpy.init(args=["--ros-args", "-p", "mode:=realtime", "-p", f"driver:={driver}",
                         "-p", "n_outputs:=2", "-p", "n_inputs:=2",
                         "-p", "u_min:=[-1.0, 0.0]", "-p", "u_max:=[1.0, 10.0]",
                         "-p", "safe_command:=[0.0, 2.0]", "-p", "max_missed_samples:=5"])
        node = PlantHwNode()
        made.append(node)
        node.node.trigger_configure()     # a lifecycle node: configure opens the device
        node.node.trigger_activate()
        return node
    yield build
    for node in made:
        node.node.destroy_node()
    rclpy.try_shutdown()


def test_plant_hw_reads_n_outputs_and_writes_r_inputs_clamped_per_input(plant_hw):
    """y(0) is the driver's (2,) reading; a command is clamped input by input, then written."""
    node = plant_hw(f"{__name__}:VectorDriver")
    assert node.plant_reset().tolist() == [0.5, 1.5]
    u = node._command_value(np.array([5.0, -3.0]))
    assert u.tolist() == [1.0, 0.0] and node.clipped == 1
    node.command_accepted(u)
    assert [w.tolist() for w in node.driver.written] == [[1.0, 0.0]]
    assert node.safe_command.tolist() == [0.0, 2.0]


def test_plant_hw_takes_a_reading_of_another_size_as_a_device_fault(plant_hw):
    """a 3-value reading for 2 outputs is a fault naming both sizes; the last reading holds."""
    node = plant_hw(f"{__name__}:WideDriver")
    node.t_start = 0.0
    y = node.plant_step(np.zeros(2))
    assert y.tolist() == [0.0, 0.0]          # the last (initial) reading, within the policy
    assert "read returned 3 values; the plant has 2 outputs" in node.io_faults[0]["error"]
    assert node.u_held.tolist() == [0.0, 2.0]   # safe_command, input by input


def test_plant_sim_refuses_a_model_of_other_sizes(tmp_path, domain):
    """a 2 x 2 model in a plant_sim started without the sizes: one line, exit 2."""
    config = tmp_path / "decoupled.yaml"
    config.write_text("plant_sim:\n  ros__parameters:\n    model: decoupled\n    channels: 2\n")
    r = subprocess.run([PLANT_SIM, "--ros-args", "--params-file", str(config)],
                       env=ros_env(domain), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "n = 2 outputs and r = 2 inputs" in lines[0], r.stderr
