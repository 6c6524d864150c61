"""The hardware station: the same ports as the sim station, backed by the Go1 over UDP.

Inputs `action` (12), `estop` (1; hardware only), `base_state` (13; only with
base_state_source "external"); outputs `state_estimated` (37), `low_state` (50) and
`hardware_status` (6; hardware only, see go1_hardware.STATUS). Run it with
`hardware_simulator_config(hw)` (real time) and close it when done.
"""

from __future__ import annotations

from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.framework import Diagram, DiagramBuilder

from dynaflow_drake.hardware.config import Go1Hardware
from dynaflow_drake.hardware.go1_hardware import Go1HardwareInterface
from dynaflow_drake.robot.config import GO1, Go1Config


class HardwareStation(Diagram):
    """A Diagram around Go1HardwareInterface; `close()` (or `with`) sits the robot down and stops the link."""

    def __init__(self, hw: Go1Hardware, cfg: Go1Config = GO1):
        super().__init__()
        b = DiagramBuilder()
        self.interface = b.AddNamedSystem("go1_hardware", Go1HardwareInterface(hw, cfg))
        for i in range(self.interface.num_input_ports()):
            port = self.interface.get_input_port(i)
            b.ExportInput(port, port.get_name())
        for i in range(self.interface.num_output_ports()):
            port = self.interface.get_output_port(i)
            b.ExportOutput(port, port.get_name())
        b.BuildInto(self)
        self.set_name("go1_hardware_station")

    def close(self) -> None:
        self.interface.close()

    def __enter__(self) -> "HardwareStation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_hardware_station(hw: Go1Hardware, cfg: Go1Config = GO1) -> HardwareStation:
    """Build the hardware station (validates `hw`; UserInputError names the bad key)."""
    return HardwareStation(hw, cfg)


def hardware_simulator_config(hw: Go1Hardware) -> SimulatorConfig:
    """Real-time pacing for a diagram that contains the hardware station."""
    return SimulatorConfig(target_realtime_rate=1.0, max_step_size=hw.period, publish_every_time_step=False)
