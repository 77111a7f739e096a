"""Turn :mod:`skobj_ros.core.diagnostics` statuses into a diagnostic_msgs/DiagnosticArray."""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue


def to_diagnostic_array(statuses, stamp, hardware_id):
    """Return the DiagnosticArray every node of the package publishes on ``/diagnostics``."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = [
        DiagnosticStatus(level=bytes([s.level]), name=s.name, message=s.message,
                         hardware_id=hardware_id,
                         values=[KeyValue(key=k, value=v) for k, v in s.values])
        for s in statuses]
    return msg
