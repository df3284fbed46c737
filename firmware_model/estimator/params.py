"""The estimator's parameters, for the flight controller's table: ArduCopter's names, units and defaults (EKF3
and the EKF failsafe), and ``HX_EKF_*`` for hexlink's own. ``config.config_from_params`` turns them into an
``EstimatorConfig``; ``failsafe.EkfCheck`` reads FS_EKF_THRESH, the autopilot FS_EKF_ACTION.

``firmware_model.params.parameter_table`` adds them to the flight controller's table.
"""

from __future__ import annotations

from firmware_model.param_def import ParamDef

FS_EKF_ACTIONS = "1 LAND, 2 ALT_HOLD, 3 LAND even in STABILIZE"

ESTIMATOR_PARAMS = (
    ParamDef("FS_EKF_ACTION", 1, 1, 3, "", f"EKF failsafe action: {FS_EKF_ACTIONS}", integer=True),
    ParamDef("FS_EKF_THRESH", 0.8, 0, 1, "",
             "EKF failsafe: variance (test ratio) threshold; 0.6 strict, 0.8 default, 1.0 relaxed, 0 off"),
    ParamDef("EK3_GYRO_P_NSE", 0.015, 0.0001, 0.1, "rad/s", "EKF: gyro noise"),
    ParamDef("EK3_ACC_P_NSE", 0.35, 0.01, 1.0, "m/s/s", "EKF: accelerometer noise"),
    ParamDef("EK3_GBIAS_P_NSE", 0.001, 0.00001, 0.001, "rad/s/s", "EKF: gyro bias random walk"),
    ParamDef("EK3_ABIAS_P_NSE", 0.02, 0.00001, 0.02, "m/s/s/s", "EKF: accelerometer bias random walk"),
    ParamDef("EK3_VELNE_M_NSE", 0.3, 0.05, 5.0, "m/s", "EKF: GPS horizontal velocity noise (floor)"),
    ParamDef("EK3_VELD_M_NSE", 0.5, 0.05, 5.0, "m/s", "EKF: GPS vertical velocity noise (floor)"),
    ParamDef("EK3_POSNE_M_NSE", 0.5, 0.1, 10.0, "m", "EKF: GPS horizontal position noise (floor)"),
    ParamDef("EK3_ALT_M_NSE", 2.0, 0.1, 100.0, "m", "EKF: barometer height noise"),
    ParamDef("EK3_MAG_M_NSE", 0.05, 0.01, 0.5, "Gauss", "EKF: magnetometer noise"),
    ParamDef("EK3_VEL_I_GATE", 500, 100, 1000, "SD*100", "EKF: GPS velocity innovation gate", integer=True),
    ParamDef("EK3_POS_I_GATE", 500, 100, 1000, "SD*100", "EKF: GPS position innovation gate", integer=True),
    ParamDef("EK3_HGT_I_GATE", 500, 100, 1000, "SD*100", "EKF: height innovation gate", integer=True),
    ParamDef("EK3_MAG_I_GATE", 300, 100, 1000, "SD*100", "EKF: magnetometer (heading) innovation gate",
             integer=True),
    ParamDef("EK3_GLITCH_RAD", 25, 10, 100, "m",
             "EKF: a GPS glitch larger than this resets to GPS after HX_EKF_RETRY_S; smaller ones are absorbed",
             integer=True),
    ParamDef("EK3_CHECK_SCALE", 100, 50, 200, "%", "EKF: scales the GPS accuracy limits of alignment and pre-arm",
             integer=True),
    ParamDef("COMPASS_DEC", 0.2211, -3.142, 3.142, "rad",
         "magnetic declination (east positive); the default is home's (docs/autopilot.md)"),
    ParamDef("HX_EKF_RATE", 100, 10, 400, "Hz", "EKF covariance prediction and fusion rate"),
    ParamDef("HX_EKF_RETRY_S", 7, 1, 60, "s",
             "EKF: no GPS fused this long: dead reckoning ends (GPS lost) or the position resets to it (a glitch)"),
)
