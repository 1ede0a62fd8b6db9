/* Generated from quadplan/flight/segment_layout.py by `python -m quadplan.flight.segment_layout`: do not edit. */
#ifndef QUADPLAN_SEGMENT_LAYOUT_H
#define QUADPLAN_SEGMENT_LAYOUT_H
#include <stdint.h>

#define QP_LAYOUT_DIGEST "fda15168f7d896ef"

/* The controller bound to one MjData (control.Controller.stepper). */
typedef struct {
    int64_t qpos_adr;  /* qpos address of the quad's position */
    int64_t qvel_adr;  /* qvel address of its linear velocity */
    int64_t quat_adr;  /* sensordata address of the body quaternion (w, x, y, z) */
    int64_t gyro_adr;  /* sensordata address of the gyro's body rates */
    int64_t ctrl_adr;  /* ctrl address of the first of the four rotors */
    int64_t outer_every;  /* physics steps per outer (position / velocity) update */
    int64_t inner_every;  /* physics steps per inner (attitude / rate) update */
    double dt_outer;  /* s */
    double dt_inner;  /* s */
    double mass;  /* kg, the controller's belief */
    double inertia[3];  /* kg m^2, body principal inertia */
    double f_lo;  /* N, a rotor's thrust range */
    double f_hi;  /* N */
    double ainv[16];  /* inverse allocation matrix, row-major: rotor thrusts from (T, tau_x, tau_y, tau_z) */
    double kp_xy;  /* Gains: position -> velocity */
    double kp_z;
    double kv_xy;  /* Gains: velocity -> acceleration (PI) */
    double ki_xy;
    double kv_z;
    double ki_z;
    double v_max_xy;  /* m/s */
    double v_max_z;  /* m/s */
    double tan_tilt;  /* tan(tilt_max - tilt_margin) */
    double kq2_rp;  /* 2 kq_rp: attitude error (the quaternion's vector part, sin(angle / 2)) -> rate */
    double kq2_yaw;  /* 2 kq_yaw */
    double rate_max_rp;  /* rad/s */
    double rate_max_yaw;  /* rad/s */
    double kw_rp;  /* Gains: body-rate PI */
    double ki_w_rp;
    double kw_yaw;
    double ki_w_yaw;
    double i_limit;  /* bound of the integrals */
    double i_limit_xy;  /* bound of the horizontal velocity integrals (the wind hold) */
    double hover_thrust;  /* N, the collective before the first outer update */
} qp_stepper_params;

/* The physics segment between planner ticks (sim._CSegment). */
typedef struct {
    int64_t qpos_adr;  /* qpos address of the quad's free joint (position, quaternion) */
    int64_t qvel_adr;  /* qvel address of its linear velocity */
    int64_t quat_adr;  /* sensordata address of the body quaternion */
    int64_t act_adr;  /* act address of the first of the four rotors */
    int64_t quad_body;  /* body id of the airframe (where the gust pushes) */
    int64_t quad_geom;  /* geom id of its collision geom (clearances) */
    int64_t n_movers;  /* moving obstacles: the mocap bodies 0 .. n_movers - 1 */
    int64_t n_steps;  /* physics steps of the time limit */
    int64_t tick_every;  /* physics steps per planner tick */
    int64_t outer_every;  /* physics steps per gust update (the controller's outer rate) */
    int64_t tele_every;  /* physics steps per telemetry sample */
    int64_t stop_on_collision;  /* 1: the first contact ends the episode */
    double dt;  /* s, physics step */
    double goal[3];  /* m, (x, y, z) */
    int64_t goal_3d;  /* 1: the goal is reached in 3-D (else horizontally; goal[2] unused) */
    double goal_tolerance;  /* m */
    double altitude;  /* m, the cruise altitude */
    double takeoff_tolerance;  /* m: cruise starts within this of the altitude */
    double near_distance;  /* m: obstacles nearer get their clearance every step */
    double gust_decay;  /* the gust's Ornstein-Uhlenbeck decay per outer update */
    double gust_kick;  /* N, its kick per standard normal */
    double arena[2];  /* m, (x, y) size */
    double arena_top;  /* m: above this by 1 m the flight has diverged (inf: no top) */
} qp_segment_config;

/* One telemetry sample; n_movers (x, y, z) triples follow it. */
typedef struct {
    double t;  /* s, sim time */
    double pos[3];  /* m, world position */
    double quat[4];  /* body quaternion (w, x, y, z) */
    double vel[3];  /* m/s, world linear velocity */
    double vel_sp[3];  /* m/s, the controller's velocity setpoint */
    double att_sp[4];  /* its attitude setpoint (w, x, y, z) */
    double thrust[4];  /* N, the rotors' thrusts (actuator activations) */
} qp_telemetry_row;

/* Every structure and its fields: the module reports their sizeof and offsetof (LAYOUT). */
#define QP_LAYOUT(STRUCT, FIELD) \
    STRUCT(StepperParams, qp_stepper_params) \
    FIELD(qp_stepper_params, qpos_adr) \
    FIELD(qp_stepper_params, qvel_adr) \
    FIELD(qp_stepper_params, quat_adr) \
    FIELD(qp_stepper_params, gyro_adr) \
    FIELD(qp_stepper_params, ctrl_adr) \
    FIELD(qp_stepper_params, outer_every) \
    FIELD(qp_stepper_params, inner_every) \
    FIELD(qp_stepper_params, dt_outer) \
    FIELD(qp_stepper_params, dt_inner) \
    FIELD(qp_stepper_params, mass) \
    FIELD(qp_stepper_params, inertia) \
    FIELD(qp_stepper_params, f_lo) \
    FIELD(qp_stepper_params, f_hi) \
    FIELD(qp_stepper_params, ainv) \
    FIELD(qp_stepper_params, kp_xy) \
    FIELD(qp_stepper_params, kp_z) \
    FIELD(qp_stepper_params, kv_xy) \
    FIELD(qp_stepper_params, ki_xy) \
    FIELD(qp_stepper_params, kv_z) \
    FIELD(qp_stepper_params, ki_z) \
    FIELD(qp_stepper_params, v_max_xy) \
    FIELD(qp_stepper_params, v_max_z) \
    FIELD(qp_stepper_params, tan_tilt) \
    FIELD(qp_stepper_params, kq2_rp) \
    FIELD(qp_stepper_params, kq2_yaw) \
    FIELD(qp_stepper_params, rate_max_rp) \
    FIELD(qp_stepper_params, rate_max_yaw) \
    FIELD(qp_stepper_params, kw_rp) \
    FIELD(qp_stepper_params, ki_w_rp) \
    FIELD(qp_stepper_params, kw_yaw) \
    FIELD(qp_stepper_params, ki_w_yaw) \
    FIELD(qp_stepper_params, i_limit) \
    FIELD(qp_stepper_params, i_limit_xy) \
    FIELD(qp_stepper_params, hover_thrust) \
    STRUCT(SegmentConfig, qp_segment_config) \
    FIELD(qp_segment_config, qpos_adr) \
    FIELD(qp_segment_config, qvel_adr) \
    FIELD(qp_segment_config, quat_adr) \
    FIELD(qp_segment_config, act_adr) \
    FIELD(qp_segment_config, quad_body) \
    FIELD(qp_segment_config, quad_geom) \
    FIELD(qp_segment_config, n_movers) \
    FIELD(qp_segment_config, n_steps) \
    FIELD(qp_segment_config, tick_every) \
    FIELD(qp_segment_config, outer_every) \
    FIELD(qp_segment_config, tele_every) \
    FIELD(qp_segment_config, stop_on_collision) \
    FIELD(qp_segment_config, dt) \
    FIELD(qp_segment_config, goal) \
    FIELD(qp_segment_config, goal_3d) \
    FIELD(qp_segment_config, goal_tolerance) \
    FIELD(qp_segment_config, altitude) \
    FIELD(qp_segment_config, takeoff_tolerance) \
    FIELD(qp_segment_config, near_distance) \
    FIELD(qp_segment_config, gust_decay) \
    FIELD(qp_segment_config, gust_kick) \
    FIELD(qp_segment_config, arena) \
    FIELD(qp_segment_config, arena_top) \
    STRUCT(TelemetryRow, qp_telemetry_row) \
    FIELD(qp_telemetry_row, t) \
    FIELD(qp_telemetry_row, pos) \
    FIELD(qp_telemetry_row, quat) \
    FIELD(qp_telemetry_row, vel) \
    FIELD(qp_telemetry_row, vel_sp) \
    FIELD(qp_telemetry_row, att_sp) \
    FIELD(qp_telemetry_row, thrust)

#endif
