"""PyBullet Panda + breast phantom + ultrasound probe simulator, phantom geometry, scenarios and scripted clinician."""
