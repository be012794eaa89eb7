"""The uORB topics the bridge's logger writes, in PX4 v1.14's formats and at its logger's default intervals.

Each format is the ``F`` text PX4 v1.14's logger writes for the topic (its ``msg/*.msg`` fields as PX4's message
generator lays them out: sorted by element size, 8 bytes first, a trailing ``_padding0`` to 8-byte alignment that
the data does not carry), so that pyulog, PlotJuggler and Flight Review read our logs by PX4's field names and
units. Intervals are ``src/modules/logger/logged_topics.cpp``'s default set (0: every update). ``actuator_outputs``
is not logged: the reduced dynamics have no motors (the JSBSim model's are not exported yet).
"""

from __future__ import annotations

from sitl_bridge.ulog import Topic

FORMATS = {
    "vehicle_local_position": (
        100, "uint64_t timestamp;uint64_t timestamp_sample;uint64_t ref_timestamp;double ref_lat;double ref_lon;"
             "float x;float y;float z;float[2] delta_xy;float delta_z;float vx;float vy;float vz;float z_deriv;"
             "float[2] delta_vxy;float delta_vz;float ax;float ay;float az;float heading;float delta_heading;"
             "float ref_alt;float dist_bottom;float eph;float epv;float evh;float evv;float vxy_max;float vz_max;"
             "float hagl_min;float hagl_max;bool xy_valid;bool z_valid;bool v_xy_valid;bool v_z_valid;"
             "uint8_t xy_reset_counter;uint8_t z_reset_counter;uint8_t vxy_reset_counter;uint8_t vz_reset_counter;"
             "uint8_t heading_reset_counter;bool heading_good_for_control;bool xy_global;bool z_global;"
             "bool dist_bottom_valid;uint8_t dist_bottom_sensor_bitfield;bool dead_reckoning;uint8_t[1] _padding0;"),
    "vehicle_global_position": (
        200, "uint64_t timestamp;uint64_t timestamp_sample;double lat;double lon;float alt;float alt_ellipsoid;"
             "float delta_alt;float eph;float epv;float terrain_alt;uint8_t lat_lon_reset_counter;"
             "uint8_t alt_reset_counter;bool terrain_alt_valid;bool dead_reckoning;uint8_t[4] _padding0;"),
    "vehicle_attitude": (
        50, "uint64_t timestamp;uint64_t timestamp_sample;float[4] q;float[4] delta_q_reset;"
            "uint8_t quat_reset_counter;uint8_t[7] _padding0;"),
    "vehicle_status": (
        0, "uint64_t timestamp;uint64_t armed_time;uint64_t takeoff_time;uint64_t nav_state_timestamp;"
           "uint16_t failure_detector_status;uint8_t arming_state;uint8_t latest_arming_reason;"
           "uint8_t latest_disarming_reason;uint8_t nav_state_user_intention;uint8_t nav_state;uint8_t hil_state;"
           "uint8_t vehicle_type;bool failsafe;bool failsafe_and_user_took_over;bool gcs_connection_lost;"
           "uint8_t gcs_connection_lost_counter;bool high_latency_data_link_lost;bool is_vtol;"
           "bool is_vtol_tailsitter;bool in_transition_mode;bool in_transition_to_fw;uint8_t system_type;"
           "uint8_t system_id;uint8_t component_id;bool safety_button_available;bool safety_off;"
           "bool power_input_valid;bool usb_connected;bool open_drone_id_system_present;"
           "bool open_drone_id_system_healthy;bool parachute_system_present;bool parachute_system_healthy;"
           "bool avoidance_system_required;bool avoidance_system_valid;bool rc_calibration_in_progress;"
           "bool calibration_enabled;bool pre_flight_checks_pass;uint8_t[6] _padding0;"),
    "vehicle_gps_position": (
        500, "uint64_t timestamp;uint64_t timestamp_sample;uint64_t time_utc_usec;uint32_t device_id;int32_t lat;"
             "int32_t lon;int32_t alt;int32_t alt_ellipsoid;float s_variance_m_s;float c_variance_rad;float eph;"
             "float epv;float hdop;float vdop;int32_t noise_per_ms;int32_t jamming_indicator;float vel_m_s;"
             "float vel_n_m_s;float vel_e_m_s;float vel_d_m_s;float cog_rad;int32_t timestamp_time_relative;"
             "float heading;float heading_offset;float heading_accuracy;float rtcm_injection_rate;"
             "uint16_t automatic_gain_control;uint8_t fix_type;uint8_t jamming_state;uint8_t spoofing_state;"
             "bool vel_ned_valid;uint8_t satellites_used;uint8_t selected_rtcm_instance;uint8_t[4] _padding0;"),
    "battery_status": (
        200, "uint64_t timestamp;float voltage_v;float voltage_filtered_v;float current_a;float current_filtered_a;"
             "float current_average_a;float discharged_mah;float remaining;float scale;float time_remaining_s;"
             "float temperature;float[14] voltage_cell_v;float max_cell_voltage_delta;uint32_t custom_faults;"
             "float average_power;float available_energy;float full_charge_capacity_wh;float remaining_capacity_wh;"
             "float design_capacity;float nominal_voltage;uint16_t capacity;uint16_t cycle_count;"
             "uint16_t average_time_to_empty;uint16_t serial_number;uint16_t manufacture_date;"
             "uint16_t state_of_health;uint16_t max_error;uint16_t interface_error;uint16_t faults;"
             "uint16_t average_time_to_full;uint16_t over_discharge_count;bool connected;uint8_t cell_count;"
             "uint8_t source;uint8_t priority;uint8_t id;bool is_powering_off;bool is_required;uint8_t warning;"
             "uint8_t mode;uint8_t[1] _padding0;"),
    "trajectory_setpoint": (
        200, "uint64_t timestamp;float[3] position;float[3] velocity;float[3] acceleration;float[3] jerk;float yaw;"
             "float yawspeed;"),
    "vehicle_local_position_setpoint": (
        100, "uint64_t timestamp;float x;float y;float z;float vx;float vy;float vz;float[3] acceleration;"
             "float[3] thrust;float yaw;float yawspeed;"),
    "vehicle_command": (
        0, "uint64_t timestamp;double param5;double param6;float param1;float param2;float param3;float param4;"
           "float param7;uint32_t command;uint8_t target_system;uint8_t target_component;uint8_t source_system;"
           "uint8_t source_component;uint8_t confirmation;bool from_external;uint8_t[2] _padding0;"),
    "vehicle_command_ack": (
        0, "uint64_t timestamp;uint32_t command;int32_t result_param2;uint8_t result;uint8_t result_param1;"
           "uint8_t target_system;uint8_t target_component;bool from_external;uint8_t[3] _padding0;"),
}
"""Topic -> (logging interval ms, PX4 v1.14's format text)."""


def topic(name: str) -> Topic:
    """The ``Topic`` of ``name`` (a key of ``FORMATS``)."""
    interval_ms, text = FORMATS[name]
    fields = tuple(tuple(f.rsplit(" ", 1)) for f in text.rstrip(";").split(";"))
    return Topic(name, fields, interval_ms)


TOPICS = tuple(topic(name) for name in FORMATS)
"""Every logged topic; a topic's ``msg_id`` in a log is its index here."""

NAV_STATE = {"MANUAL": 0, "ALTCTL": 1, "POSCTL": 2, "MISSION": 3, "HOLD": 4, "RETURN": 5, "LAND": 18,
             "TAKEOFF": 17, "OFFBOARD": 14, "STABILIZED": 15, "FOLLOW_TARGET": 19, "ORBIT": 21}
"""``vehicle_status.nav_state`` (PX4 v1.14's NAVIGATION_STATE_*) of each of the bridge's flight modes, by name."""
NAV_STATE_DESCEND, NAV_STATE_TERMINATION = 12, 13
ARMING_STATE_STANDBY, ARMING_STATE_ARMED = 1, 2
