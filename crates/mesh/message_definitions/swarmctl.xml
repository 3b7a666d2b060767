<?xml version="1.0"?>
<!--
  swarmctl mesh dialect: what the agents of a bridging swarm (and the ground radios they
  bridge) broadcast to one another over the mesh radio. A private dialect extension: message
  ids 44000 - 44009, a range that all.xml (mavlink 0.21's copy) allocates to no dialect and in
  which no message of that copy is defined. Not an include of common.xml: the mesh carries
  only these two messages (the flight controllers' MAVLink stays on their own links).

  The Rust side (crates/mesh/src/message.rs) is written by hand against this file; the test
  crates/mesh/tests/dialect.rs reads this file, computes each message's CRC_EXTRA and wire
  layout by MAVLink's rules and checks them against the code.
-->
<mavlink>
  <version>1</version>
  <dialect>44</dialect>
  <messages>
    <message id="44000" name="SWARM_MESH_NODE">
      <description>One agent's broadcast for one decision period, sent twice per period (DGN's two rounds): phase 1 carries the node's own features (position, last action, degree, the two targets it observes), phase 2 the same plus its first-layer latent, computed from the phase-1 broadcasts it heard. Sent only while the agent relays (GUIDED, armed, airborne): an agent not heard is not in anyone's graph.</description>
      <field type="uint32_t" name="decision">Decision index: periods since the episode started (the same on every agent: the mission's clock).</field>
      <field type="int32_t" name="lat" units="degE7">Latitude (WGS84) of the agent, as its flight controller reported it.</field>
      <field type="int32_t" name="lon" units="degE7">Longitude (WGS84) of the agent.</field>
      <field type="int32_t" name="alt" units="mm">Altitude (MSL) of the agent, as GLOBAL_POSITION_INT.alt (the map projection uses it).</field>
      <field type="int32_t" name="t1_lat" units="degE7">Latitude of the first target this node observes (node feature 5-6).</field>
      <field type="int32_t" name="t1_lon" units="degE7">Longitude of that target.</field>
      <field type="int32_t" name="t1_alt" units="mm">Altitude (MSL) of that target.</field>
      <field type="int32_t" name="t2_lat" units="degE7">Latitude of the second target this node observes (node features 7-8).</field>
      <field type="int32_t" name="t2_lon" units="degE7">Longitude of that target.</field>
      <field type="int32_t" name="t2_alt" units="mm">Altitude (MSL) of that target.</field>
      <field type="float" name="latent_scale">Quantization step of latent: value = latent[i] * latent_scale. 0 in phase 1.</field>
      <field type="uint8_t" name="phase">1: features, 2: features and latent.</field>
      <field type="uint8_t" name="last_action">The agent's last action, 0..8 (4: hold).</field>
      <field type="uint8_t" name="degree">How many nodes the agent heard in the last period (observation v2's degree).</field>
      <field type="uint8_t" name="latent_len">Number of valid entries in latent (0 in phase 1).</field>
      <field type="int8_t[64]" name="latent">First attention layer's output, int8 with a per-message scale (symmetric, round to nearest, scale = max|x| / 127).</field>
    </message>
    <message id="44001" name="SWARM_MESH_TARGET">
      <description>A ground radio's (target's) position. Broadcast by the radio itself (hops 0, age 0) and relayed by every agent that hears a newer copy than it holds (gossip), with the copy's age at the time of sending and one hop more, up to a hop limit, so that an agent out of the target's range still knows where it was and how old that is.</description>
      <field type="uint32_t" name="age_ms" units="ms">Age of this position when this copy was sent.</field>
      <field type="int32_t" name="lat" units="degE7">Latitude (WGS84) of the target.</field>
      <field type="int32_t" name="lon" units="degE7">Longitude (WGS84) of the target.</field>
      <field type="int32_t" name="alt" units="mm">Altitude (MSL) of the target.</field>
      <field type="uint8_t" name="target">The target's index in the mission (0: T1).</field>
      <field type="uint8_t" name="hops">Relays this copy went through (0: from the ground radio itself).</field>
    </message>
  </messages>
</mavlink>
