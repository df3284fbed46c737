"""The flight-controller process's options, declared once (``hexlink.link.options``): its parser,
``hexlink fc``, ``hexlink sitl`` and the launcher all derive from this class."""

from __future__ import annotations

from dataclasses import dataclass

from firmware_model.control.loader import is_plugin_spec, parse_spec
from hexlink.link.options import ProcessOptions, option

CONTROLLERS = ("smc", "pid")


@dataclass(frozen=True)
class FcOptions(ProcessOptions):
    listen: str | None = option(None, "the sim-link address to listen on (default 127.0.0.1:9002+10N)",
                                metavar="HOST:PORT")
    controller: str = option("smc", "the attitude/altitude law: smc or pid (HX_CTRL switches it live), or your "
                                    "own, package.module:Class, importable by this process (docs/controllers.md)",
                             metavar="smc|pid|MODULE:CLASS")
    preset: str = option("default", "gain preset in controllers.toml: default (flies at 400 Hz) or paper "
                                    "(Tables 2 and 3)")
    feedforward: bool | None = option(None, "PID hover feed-forward on or off (default: the preset's)")
    ideal_actuator: bool = option(False, "mix without clipping omega^2 at 0 (a diagnostic, not flyable)")
    airframe: str | None = option(None, "the controller's airframe configuration (default: its nominal "
                                        "data/airframe.toml; a simulator vehicle file works too)",
                                  flags=("--airframe", "--vehicle"), metavar="FILE.toml")
    airframe_set: tuple[str, ...] = option((), "change a parameter of the controller's airframe, e.g. "
                                               "body.mass_kg=2.5 (repeatable)",
                                           flags=("--airframe-set", "--set"), metavar="KEY=VALUE")
    reference: str | None = option(None, "fly this scripted reference from start-up, e.g. 'paper', 'z=5' or "
                                         "'0:z=2; 10:z=5,yaw=90deg'; without it the autopilot waits for a ground "
                                         "station")
    gcs: tuple[str, ...] = option((), "another ground-station link: udpout:HOST:PORT, udpin:HOST:PORT or "
                                      "tcpin:HOST:PORT (repeatable; defaults udpout:127.0.0.1:14550+10N and "
                                      "tcpin:127.0.0.1:5760+10N; 'none' drops the defaults)", metavar="URL")
    params: str | None = option(None, "parameter file (NAME VALUE lines) loaded at start; never written "
                                      "(--params-save keeps changes)", metavar="FILE.parm")
    params_save: str | None = option(None, "parameter store: loaded at start if it exists (after --params), "
                                           "then written as the whole list, atomically, at start and on every "
                                           "change", metavar="FILE.parm")
    mission_file: str | None = option(None, "the stored missions, fences and rally points: loaded at start (a "
                                            "damaged file is refused with a warning), written atomically after "
                                            "every upload or clear (default: FILE.plans.json beside --params-save "
                                            "FILE.parm, else kept in memory only)", metavar="FILE.json")
    signing_passphrase: str | None = option(None, "MAVLink 2 signing: the key is SHA-256 of TEXT (as MAVProxy's "
                                                  "`signing setup TEXT`); commands are then obeyed only when signed "
                                                  "(docs/security.md)", metavar="TEXT")
    signing_key_file: str | None = option(None, "MAVLink 2 signing with the 32-byte key in FILE (raw or 64 hex "
                                                "digits; keeps the secret out of process listings)", metavar="FILE")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.controller not in CONTROLLERS:
            if not is_plugin_spec(self.controller):
                raise ValueError(f"--controller must be one of {CONTROLLERS} or package.module:Class, "
                                 f"got {self.controller!r}")
            parse_spec(self.controller)      # the syntax here; the import in the controller process
        if self.signing_passphrase is not None and self.signing_key_file is not None:
            raise ValueError("give --signing-passphrase or --signing-key-file, not both")
        if self.signing_passphrase == "":
            raise ValueError("--signing-passphrase must not be empty")
