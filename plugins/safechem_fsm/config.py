"""Config models of the FSM backup (``fsm``) and the scripted demonstrator (``fsm-demo``).

Plain pydantic, no casadi or torch imports, so `safechem-shield plugins` and the schema export
can read them without the optional dependencies.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from safechem_core.schemas import StrictModel


class FsmConfig(StrictModel):
    """The FSM backup controller: deliberately slow, conservative motions (paper: the rule-based
    controllers take longer than the learned policies but make reliable progress)."""

    task: str | None = Field(
        None, description="task served ('lift', 'pick_place', 'insertion'); None: TaskState.task"
    )
    speed: float = Field(
        0.65, gt=0.0, le=1.0, description="free motions: fraction of the joint velocity limits"
    )
    precise_speed: float = Field(
        0.25, gt=0.0, le=1.0, description="reach / place / insert: fraction of the velocity limits"
    )
    min_motion_s: float = Field(0.3, ge=0.0, description="shortest motion between waypoints (s)")
    side_pitch_deg: float = Field(
        30.0, ge=0.0, le=60.0, description="side grasps: downward pitch of the approach axis"
    )
    pre_dist_m: float = Field(0.07, gt=0.0, le=0.3, description="pre-grasp stand-off (m)")
    pre_height_m: float = Field(
        0.10, ge=0.0, le=0.3, description="first approach waypoint above the pre-grasp (m)"
    )
    arrive_tol_m: float = Field(0.006, gt=0.0, description="TCP distance that counts as arrived")
    settle_steps: int = Field(
        10, ge=0, description="control steps to wait after a motion before moving on anyway"
    )
    grip_squeeze_m: float = Field(
        0.01, ge=0.0, le=0.08, description="closed command = object diameter minus this (m)"
    )
    tcp_speed_mps: float = Field(0.5, gt=0.0, description="free motions: peak TCP speed (m/s)")
    reach_tcp_speed_mps: float = Field(
        0.2, gt=0.0, description="reach and retreat around the object: peak TCP speed (m/s)"
    )
    precise_tcp_speed_mps: float = Field(
        0.045, gt=0.0, description="place / insert a held object: peak TCP speed (m/s)"
    )
    close_steps: int = Field(10, ge=1, description="steps to squeeze before lifting")
    grasp_timeout_steps: int = Field(60, ge=1, description="steps without a grasp -> retry")
    release_steps: int = Field(12, ge=1, description="steps to open before retreating")
    lost_steps: int = Field(3, ge=1, description="steps without a grasp that mean it was lost")
    max_retries: int = Field(2, ge=0, description="grasp retries before declaring unrecoverable")
    tipped_deg: float = Field(
        30.0, gt=0.0, lt=90.0, description="object tilt beyond which the state is unrecoverable"
    )
    reach_min_m: float = Field(0.25, ge=0.0, description="closest serviceable object (m, xy)")
    reach_max_m: float = Field(0.80, gt=0.0, description="farthest serviceable object (m, xy)")


class FsmDemoConfig(FsmConfig):
    """The scripted demonstrator: the FSM's phases, faster and with human-like variation.

    Randomness comes from its own generator: env i's episode k (counted by resets) draws from
    ``SeedSequence(seed, spawn_key=(i, k))``, or from an explicit per-episode seed
    (`FsmDemonstrator.seed_episodes`).
    """

    seed: int = Field(0, ge=0, description="seed of the demonstrator's own generator")
    speed: float = Field(0.85, gt=0.0, le=1.0, description="free motions (fraction of limits)")
    precise_speed: float = Field(0.4, gt=0.0, le=1.0, description="precise motions")
    tcp_speed_mps: float = Field(0.8, gt=0.0)
    reach_tcp_speed_mps: float = Field(0.35, gt=0.0)
    precise_tcp_speed_mps: float = Field(0.045, gt=0.0)
    min_motion_s: float = Field(0.15, ge=0.0)
    settle_steps: int = Field(4, ge=0)
    close_steps: int = Field(8, ge=1)
    release_steps: int = Field(6, ge=1)
    speed_factor: float = Field(1.0, gt=0.0, le=2.0, description="scales speed / precise_speed")
    # The spreads below are drawn once per episode and are not in the observation. Narrowing
    # them (yaw +-5 deg, pitch +-2 deg, stand-off / heights +-1 cm, speed +-5 %) lowered the
    # grasp-posture spread at one object position from 0.04-0.37 to 0.03-0.11 rad per joint
    # but the quick ensemble then lifted the vial in 3-10 of 48 episodes instead of 39
    # (docs/results/policy_recipe.md): the diversity covers the states a learned policy
    # drifts into. The hand flip, a binary choice, is off (on lift it moved no joint's spread
    # measurably: the hand is symmetric and the grasp plan takes the nearer orientation).
    speed_jitter: float = Field(0.15, ge=0.0, lt=1.0, description="relative speed spread")
    yaw_deg: float = Field(20.0, ge=0.0, le=45.0, description="approach azimuth spread (+-)")
    pitch_jitter_deg: float = Field(8.0, ge=0.0, le=25.0, description="approach pitch spread")
    height_jitter_m: float = Field(0.04, ge=0.0, le=0.1, description="approach height spread")
    grasp_jitter_m: float = Field(0.006, ge=0.0, le=0.02, description="grasp point spread")
    standoff_jitter_m: float = Field(0.03, ge=0.0, le=0.08, description="pre-grasp spread")
    carry_jitter_m: float = Field(0.03, ge=0.0, le=0.1, description="carry height spread")
    hand_flip: bool = Field(
        False,
        description="side grasps: draw the hand's 180-degree flip about the approach axis at "
        "random (True) or never flip (False: a binary choice the observation does not show)",
    )
    noise_rad: float = Field(0.006, ge=0.0, le=0.05, description="smooth joint noise (rad)")
    noise_label: Literal["clean", "executed"] = Field(
        "clean",
        description="what a recorded demo stores as the action while the noise is on: "
        "'clean' the noise-free target (DART-style recovery data: the perturbed state is "
        "executed, the expert's correction is the label) or 'executed' the noisy command",
    )
    noise_corr_s: float = Field(0.3, gt=0.0, description="noise correlation time (s)")
    placing_noise: float = Field(
        0.0,
        ge=0.0,
        le=1.0,
        description="fraction of the joint noise kept while a held object is lowered onto "
        "its support or to just above its slot ('lower'), with the clean target as the label: "
        "recovery data for the final alignment, which a learned policy reaches off the demos' "
        "path. The insertion itself stays clean (its 1.5 mm of clearance jams a noisy vial: "
        "11 of 96 noisy insertions succeeded). 0: the noise fades out in every precise phase",
    )
    # DART for the gripper (pick_place, insertion): the release is the one decision the
    # observation shows only at its single step (the fingers open at once, and every later
    # state shows them open), so a policy that reaches the release pose a few millimetres past
    # it, fingers still closed, is where no demo ever was and keeps holding (measured: 0 of
    # 100 held-out pick_place episodes released the beaker, 85 carried it within 2 cm).
    release_lag_steps: int = Field(
        10,
        ge=0,
        le=50,
        description="execute the release up to this many control steps late (drawn per "
        "episode, uniform in 0..N) while the label opens on time: demos then show the closed "
        "hand at the release pose labelled 'open'. 0: off; lift has no release, so its demos "
        "are the same either way",
    )
