<?xml version="1.0"?>
<!-- The LiMA operator-station dialect: the operator PC (SteamVR trackers + Manus gloves) streams operator
     frames to the rig host. Self-contained (pymavlink ships no message definitions): HEARTBEAT keeps the
     id, fields and CRC extra of the common dialect's, so generic MAVLink tools still see a live system. -->
<mavlink>
  <version>2</version>
  <dialect>0</dialect>
  <enums>
    <enum name="LIMA_FRAME_FLAGS" bitmask="true">
      <description>Validity bits of an operator frame.</description>
      <entry value="1" name="LIMA_LEFT_WRIST_VALID"><description>Left wrist pose tracked.</description></entry>
      <entry value="2" name="LIMA_RIGHT_WRIST_VALID"><description>Right wrist pose tracked.</description></entry>
      <entry value="4" name="LIMA_LEFT_GLOVE_VALID"><description>Left glove worn, data OK.</description></entry>
      <entry value="8" name="LIMA_RIGHT_GLOVE_VALID"><description>Right glove worn, data OK.</description></entry>
      <entry value="16" name="LIMA_ENGAGED"><description>Operator clutch engaged.</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="0" name="HEARTBEAT">
      <description>The sender is alive (same layout as the common dialect's HEARTBEAT).</description>
      <field type="uint8_t" name="type">Vehicle or component type.</field>
      <field type="uint8_t" name="autopilot">Autopilot type.</field>
      <field type="uint8_t" name="base_mode">System mode bitmap.</field>
      <field type="uint32_t" name="custom_mode">Custom mode.</field>
      <field type="uint8_t" name="system_status">System status flag.</field>
      <field type="uint8_t_mavlink_version" name="mavlink_version">MAVLink version.</field>
    </message>
    <message id="42100" name="LIMA_OPERATOR_FRAME">
      <description>One operator frame: both wrist poses (tracking space, xyz + wxyz) and both gloves (rad).</description>
      <field type="uint64_t" name="time_usec" units="us">Sender's monotonic clock when the frame was assembled.</field>
      <field type="uint32_t[4]" name="age_usec" units="us">Age of left wrist, right wrist, left glove, right glove samples at time_usec.</field>
      <field type="float[14]" name="wrist_pose">Left then right wrist pose: x, y, z (m), qw, qx, qy, qz.</field>
      <field type="float[40]" name="glove">Left then right glove: 20 angles each, Manus ergonomics order (rad).</field>
      <field type="uint8_t" name="flags" enum="LIMA_FRAME_FLAGS" display="bitmask">Validity and clutch bits.</field>
    </message>
  </messages>
</mavlink>
