"""feet: foot contacts and footskate cleanup for blends.

    feet = find_feet(skeleton)                       # heel (ankle), toe, knee, hip per side, by name
    contacts = detect_contacts(motion)               # [F,K] plants of heel_L, toe_L, heel_R, toe_R, ground heights
    timing = plant_timing(contacts, start, period, cycles)   # the plants in the phase of a window
    blended = blend_timing(std_timing, [(cmp_timing, w, shift)])   # a blend's plant timing
    motion, report = clean_feet(motion, contacts, feet, root)      # feet held on their plants, legs by IK

Modules: joints (which joints are the feet), contacts (detection, the floor), timing (plants in phase,
blended), cleanup (anchors, eases, root lowering, two-bone IK).
"""

from impress.spectral.feet.cleanup import CleanupReport, clean_feet
from impress.spectral.feet.contacts import Contacts, contact_positions, contacts_from_positions, detect_contacts, runs
from impress.spectral.feet.joints import Feet, feet_of_joints, find_feet, side_and_base
from impress.spectral.feet.timing import PlantTiming, blend_timing, mean_cycle, plant_timing, window_timing

__all__ = [
    "CleanupReport",
    "Contacts",
    "Feet",
    "PlantTiming",
    "blend_timing",
    "clean_feet",
    "contact_positions",
    "contacts_from_positions",
    "detect_contacts",
    "feet_of_joints",
    "find_feet",
    "mean_cycle",
    "plant_timing",
    "runs",
    "side_and_base",
    "window_timing",
]
