// The API's enumerations with the labels the UI shows for them (values as in docs/api.md).

export const SEX = [['female', 'Female'], ['male', 'Male'], ['other', 'Other'], ['unknown', 'Unknown']];
export const SIDE = [['left', 'Left'], ['right', 'Right'], ['both', 'Both']];
export const TENDON = [
  ['none', 'None'], ['supraspinatus', 'Supraspinatus'], ['infraspinatus', 'Infraspinatus'],
  ['subscapularis', 'Subscapularis'], ['teres_minor', 'Teres minor'], ['multiple', 'Multiple'],
];
export const CONDITION = [
  ['intact', 'Intact'], ['tendinopathy', 'Tendinopathy'], ['partial_tear', 'Partial tear'],
  ['full_tear', 'Full-thickness tear'], ['repaired', 'Repaired'],
];
export const SESSION_STATUS = [['planned', 'Planned'], ['started', 'Started'], ['finished', 'Finished'], ['aborted', 'Aborted']];
export const ROLE = [['admin', 'Administrator'], ['clinician', 'Clinician'], ['teleoperator', 'Teleoperator'], ['device', 'Device']];

/** The label for a value, or the value itself when the API sends something this UI does not know yet. */
export function label(pairs, value) {
  const hit = pairs.find(([v]) => v === value);
  return hit ? hit[1] : (value ?? '');
}
