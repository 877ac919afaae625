"""The live operator station: the Manus gloves' UDP stream and the VIVE trackers as one operator source."""

from __future__ import annotations

from robots.errors import ConfigError
from teleop.manus_receiver import ManusGloveReceiver
from teleop.operator_state import OperatorState
from teleop.sources import OperatorSource
from teleop.vive import OpenVRTrackerSource, SurviveTrackerSource

__all__ = ["DeviceStation"]


class DeviceStation(OperatorSource):
    """The live operator station: Manus gloves (UDP stream) and VIVE trackers into one OperatorState.

    The clutch starts disengaged (``engaged=None``): live hands and trackers move the robot only after
    the operator engages it (:meth:`set_engaged`, wired to a pedal or key), and after every hold it
    must be engaged again. ``engaged=True`` engages at once, for a rig someone is watching.
    """

    def __init__(
        self,
        trackers: str,
        serials: dict[str, str],
        glove_host: str = "127.0.0.1",
        glove_port: int = 9760,
        state: OperatorState | None = None,
        engaged: bool | None = None,
    ):
        super().__init__(state)
        self.state.set_engaged(bool(engaged))
        kinds = {"openvr": OpenVRTrackerSource, "survive": SurviveTrackerSource}
        if trackers not in kinds:
            raise ConfigError(f"trackers must be one of {sorted(kinds)}, got {trackers!r}")
        self.trackers = kinds[trackers](serials, self.state)
        self.gloves = ManusGloveReceiver(self.state, glove_host, glove_port)

    def start(self) -> DeviceStation:
        self.gloves.start()
        try:
            self.trackers.start()
        except BaseException:
            self.gloves.stop()
            raise
        return self

    def stop(self) -> None:
        self.trackers.stop()
        self.gloves.stop()

    def set_engaged(self, engaged: bool) -> None:
        """The clutch (pedal or key): motion maps to the robot only while engaged."""
        self.state.set_engaged(engaged)

    def toggle_engaged(self) -> bool:
        engaged = not self.state.snapshot().engaged
        self.state.set_engaged(engaged)
        return engaged
