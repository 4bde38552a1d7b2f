# The executive's plan library: how each task primitive of the seed decomposes (AIRobots,
# "Task Decomposition"). Validated at start (companion/executive/plan_library.py): unknown keys,
# tasks, motion primitives, arguments or names, and cycles are errors naming file:line: field.
#
# tasks:  task primitives with typed parameters (number, bool, string, pose, poses, interval,
#         surface, object, target). A mission's tasks are checked against these.
#         The C (constraints) of the seed's TakeOff(C, Pos) ... is the mission task's `constraints`
#         block; it is inherited by every sub-task and motion primitive below it.
# plans:  for each task, one or more plans tried in order. `context` is a condition over the task's
#         parameters and the beliefs (companion/executive/beliefs.py); `for_each` makes one instance
#         per element of a list (alternative viewpoints, alternative radii). When a plan fails the
#         next applicable one is tried; when none is left the failure goes up to the parent task.
#         Steps: do (a motion primitive), achieve (a sub-task), check, wait, believe.
#         Expressions are a small safe language (companion/executive/expr.py), never Python eval.
#         String literals inside expressions are quoted: "'center'".
# reactions: conditions over the beliefs that preempt the mission at once (PRS's fact-invoked plans):
#         when `when` becomes true the executive adopts a goal of `task`; `mission: end` drops the rest of
#         the mission (it ends failed, with `reason`), `mission: suspend` suspends the preempted goal and
#         resumes it once the reaction's goal is done. Each reaction is logged as a `reaction` event with
#         its reason and the beliefs it saw. What each fault does: docs/faults.md.

tasks:
  TakeOff:
    doc: take off from the current pose and hover at alt_m above home
    params:
      alt_m: {type: number, default: 3.0, doc: "hover height above home, metres"}
  Land:
    doc: land from the current position, or at pos (a ground point) when given
    params:
      pos: {type: pose, default: null}
  Hover:
    doc: keep the pose pos (the current one when not given) for duration_s
    params:
      pos: {type: pose, default: null}
      duration_s: {type: number, default: 3.0}
  MoveTo:
    doc: move from the current pose to pos, through the path planner
    params:
      pos: {type: pose}
      face: {type: target, default: null, doc: an object to face on arrival}
  MoveCircular:
    doc: circle about center with a radius in the interval (largest radius tried first)
    params:
      center: {type: target}
      radius_interval_m: {type: interval}
      down_m: {type: number, default: null, doc: "NED down of the circle, the current one when null"}
      turns: {type: number, default: 1.0}
  Scan:
    doc: scan the surface at a stand-off (lawnmower coverage, facing it)
    params:
      surface: {type: surface}
      standoff_m: {type: number, default: 2.5}
      spacing_m: {type: number, default: 1.5}
  Inspect:
    doc: observe the object from the first reachable viewpoint, for dwell_s
    params:
      object: {type: object}
      viewpoints: {type: poses}
      dwell_s: {type: number, default: 3.0}
  Brake:
    doc: execute a hard brake from the current position
    params: {}
  Approach:
    doc: approach the surface of target and hover at standoff_m from it
    params:
      target: {type: target}
      standoff_m: {type: number, default: 2.0}
  Dock:
    doc: dock to the target surface and press on it with force_n (the contact loop, companion/supervisor/contact.py)
    params:
      target: {type: surface}
      force_n: {type: number, default: 5.0, doc: normal force held in contact (N; at most what the vehicle may push)}
      dwell_s: {type: number, default: 5.0, doc: time in contact at the force before the task succeeds}
  UnDock:
    doc: ramp the contact force down and retreat to the stand-off
    params: {}
  WallSlide:
    doc: while docked, slide the probe along the surface at the force held by the contact loop (it stays docked)
    params:
      distance_m: {type: number, doc: "length of the slide along the surface, metres (within the surface's face)"}
      direction: {type: string, default: right, doc: "right | left | up | down, as the vehicle faces the surface"}
      speed_m_s: {type: number, default: 0.05, doc: "speed along the surface (at most the contact loop's bound)"}
  ContactScan:
    doc: contact-scan a surface, rows of WallSlides (dock, slide a row, undock, move to the next row, dock, ...)
    params:
      surface: {type: surface}
      rows: {type: number, default: 2, doc: number of horizontal rows}
      spacing_m: {type: number, default: 1.0, doc: "vertical distance between rows, metres"}
      length_m: {type: number, default: 2.0, doc: "length of each row along the surface, metres"}
      force_n: {type: number, default: 5.0, doc: normal force held in contact (N)}
      dwell_s: {type: number, default: 2.0, doc: time at the force before each row's slide}
      speed_m_s: {type: number, default: 0.05, doc: speed along the surface}
  Manipulate:
    doc: manipulate an object in contact (contact issue; not implemented yet)
    params:
      object: {type: object}
      action: {type: string, default: turn}
  ReturnHome:
    doc: fly back over home at the current height (through the path planner) and land there
    params: {}
  AwaitTelemetry:
    doc: hold where the vehicle is (the preempted primitive's hold) until the autopilot's telemetry is fresh again
    params: {}

plans:
  # --- TakeOff ---------------------------------------------------------------------------------
  - name: takeoff_from_ground
    task: TakeOff
    context: landed
    body:
      - do: TakeOff
        args: {alt_m: alt_m}
  - name: takeoff_already_airborne
    doc: a restarted companion, or a vehicle already flying, just goes to the hover height
    task: TakeOff
    context: airborne
    body:
      - do: FlyLinearTo
        args: {to: "[position_ned_m[0], position_ned_m[1], -alt_m]"}

  # --- Land ------------------------------------------------------------------------------------
  - name: land_here
    task: Land
    context: airborne and pos == None
    body:
      - do: Land
  - name: land_at
    task: Land
    context: airborne and pos != None
    body:
      - achieve: MoveTo
        args: {pos: "[pos[0], pos[1], position_ned_m[2]]"}
      - do: Land
  - name: already_landed
    task: Land
    context: landed and not airborne
    body:
      - check: landed

  # --- Hover -----------------------------------------------------------------------------------
  - name: hover_here
    task: Hover
    context: airborne and pos == None
    body:
      - do: Hover
        args: {duration_s: duration_s}
  - name: hover_at
    task: Hover
    context: airborne and pos != None
    body:
      - achieve: MoveTo
        args: {pos: pos}
      - do: Hover
        args: {duration_s: duration_s}

  # --- MoveTo ----------------------------------------------------------------------------------
  - name: move_planned
    task: MoveTo
    context: airborne
    body:
      - do: FlyLinearTo
        args: {to: pos, face: face}
  - name: move_over
    doc: alternative - climb 2 m above both ends first, then plan again from there
    task: MoveTo
    context: airborne and position_ned_m[2] > -12
    body:
      - do: FlyLinearTo
        args: {to: "[position_ned_m[0], position_ned_m[1], min(position_ned_m[2], pos[2]) - 2.0]"}
      - do: FlyLinearTo
        args: {to: pos, face: face}

  # --- MoveCircular ----------------------------------------------------------------------------
  - name: circle_in_interval
    task: MoveCircular
    context: airborne
    for_each: {var: radius_m, in: "linspace(radius_interval_m[1], radius_interval_m[0], 3)"}
    body:
      - do: FlyCircular
        args: {center: center, radius_m: radius_m, down_m: down_m, turns: turns, face_center: "true"}
      - believe: {circled: center}

  # --- Scan ------------------------------------------------------------------------------------
  - name: scan_lawnmower
    task: Scan
    context: airborne and battery_remaining > 0.25
    body:
      - achieve: Approach
        args: {target: surface, standoff_m: standoff_m}
      - do: ScanPass
        args: {surface: surface, standoff_m: standoff_m, spacing_m: spacing_m}
      - believe: {scanned: surface}
  - name: scan_wide
    doc: alternative - one stand-off metre further, rows twice as far apart
    task: Scan
    context: airborne
    body:
      - do: ScanPass
        args: {surface: surface, standoff_m: standoff_m + 1.0, spacing_m: spacing_m * 2}
      - believe: {scanned: surface}

  # --- Inspect ---------------------------------------------------------------------------------
  - name: inspect_from_viewpoint
    doc: one instance per viewpoint, in the mission's order; an unreachable one fails over to the next
    task: Inspect
    context: airborne
    for_each: {var: viewpoint, in: viewpoints}
    body:
      - achieve: MoveTo
        args: {pos: viewpoint, face: object}
      - do: Hover
        args: {duration_s: dwell_s, face: object}
      - believe: {inspected: object}

  # --- Brake -----------------------------------------------------------------------------------
  - name: brake
    task: Brake
    body:
      - do: Brake

  # --- Approach --------------------------------------------------------------------------------
  - name: approach_surface
    task: Approach
    context: airborne
    body:
      - do: Approach
        args: {target: target, standoff_m: standoff_m}
      - believe: {approached: target}
  - name: approach_further
    doc: alternative - stop one metre further out
    task: Approach
    context: airborne
    body:
      - do: Approach
        args: {target: target, standoff_m: standoff_m + 1.0}
      - believe: {approached: target}

  # --- contact tasks ----------------------------------------------------------------------------
  - name: dock_after_approach
    doc: approach to one metre (the path planner keeps clear of the wall), then the contact loop closes in
    task: Dock
    context: airborne
    body:
      - achieve: Approach
        args: {target: target, standoff_m: 1.0}
      - do: Docking
        args: {target: target, force_n: force_n, dwell_s: dwell_s}
  - name: undock
    task: UnDock
    body:
      - do: UnDocking
  - name: slide_docked
    doc: the vehicle must be docked (a Dock before it); the supervisor refuses a slide otherwise
    task: WallSlide
    context: airborne
    body:
      - do: WallSlide
        args: {distance_m: distance_m, direction: direction, speed_m_s: speed_m_s}
  - name: contact_scan_rows
    doc: approach to one metre, then row by row - to the row's start at the stand-off, dock, slide, undock
    task: ContactScan
    context: airborne
    body:
      - achieve: Approach
        args: {target: surface, standoff_m: 1.0}
      - do: ContactScanPass
        args: {surface: surface, rows: rows, spacing_m: spacing_m, length_m: length_m, force_n: force_n,
               dwell_s: dwell_s, speed_m_s: speed_m_s}
      - believe: {scanned: surface}
  - name: manipulate_docked
    task: Manipulate
    context: airborne
    body:
      - do: Manipulate
        args: {object: object, action: action}

  # --- vehicle health (reactions below) ---------------------------------------------------------
  - name: return_over_home_and_land
    task: ReturnHome
    context: airborne and position_valid
    body:
      - achieve: MoveTo
        args: {pos: "[home_ned_m[0], home_ned_m[1], position_ned_m[2]]"}
      - do: Land
  - name: land_where_it_is
    doc: "alternative - the way home failed (or there is no position to fly it): land here"
    task: ReturnHome
    context: airborne
    body:
      - do: Land
  - name: hold_until_telemetry
    task: AwaitTelemetry
    body:
      - wait: telemetry_fresh or not airborne

reactions:
  - name: autopilot_rebooted_end
    doc: the autopilot restarted under the mission - its modes, home and parameters may be new; nothing resumes
    when: autopilot_rebooted
    reason: autopilot rebooted
    task: Land
    mission: end
  - name: telemetry_lost_land
    doc: the telemetry stayed stale for 10 s - the autopilot cannot be watched; land where it is
    when: airborne and not telemetry_fresh and telemetry_age_s >= 10
    reason: telemetry stale for 10 s
    task: Land
    mission: end
  - name: telemetry_stale_hold
    doc: hold (the preempted primitive stops and the vehicle holds) and wait for the telemetry; the mission goes on after
    when: airborne and not telemetry_fresh
    reason: autopilot telemetry stale
    task: AwaitTelemetry
    mission: suspend
  - name: position_lost_land
    doc: the autopilot says its position estimate is gone (it descends by itself, as PX4 does); land, do not resume
    when: airborne and telemetry_fresh and not position_valid
    reason: position estimate lost
    task: Land
    mission: end
  - name: battery_low_return
    when: airborne and battery_low and position_valid
    reason: battery low
    task: ReturnHome
    mission: end
  - name: tracking_degraded_return
    doc: the vehicle repeatedly left its e_max tube (a weak motor, gusts it cannot hold) - stop the mission, go home
    when: airborne and not tracking_ok and position_valid
    reason: tracking degraded
    task: ReturnHome
    mission: end
