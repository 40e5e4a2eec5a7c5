# An unseen robot for robustness checks: 20 actuators, ranges 0..4095 / 0..1000 and four
# bidirectional -100..100 actuators resting mid-range, 5 antagonistic pairs. Its face is random.
name: other20
actuators:
- name: a0
  min: 0
  max: 4095
  rest: 0
- name: a1
  min: 0
  max: 1000
  rest: 0
- name: a2
  min: 0
  max: 4095
  rest: 0
- name: a3
  min: 0
  max: 1000
  rest: 0
- name: a4
  min: 0
  max: 4095
  rest: 0
- name: a5
  min: 0
  max: 1000
  rest: 0
- name: a6
  min: 0
  max: 4095
  rest: 0
- name: a7
  min: 0
  max: 1000
  rest: 0
- name: a8
  min: 0
  max: 4095
  rest: 0
- name: a9
  min: 0
  max: 1000
  rest: 0
- name: a10
  min: 0
  max: 4095
  rest: 0
- name: a11
  min: 0
  max: 1000
  rest: 0
- name: a12
  min: 0
  max: 4095
  rest: 0
- name: a13
  min: 0
  max: 1000
  rest: 0
- name: a14
  min: 0
  max: 4095
  rest: 0
- name: a15
  min: 0
  max: 1000
  rest: 0
- name: bi0
  min: -100
  max: 100
  rest: 0
- name: bi1
  min: -100
  max: 100
  rest: 0
- name: bi2
  min: -100
  max: 100
  rest: 0
- name: bi3
  min: -100
  max: 100
  rest: 0
antagonistic_pairs:
- - a0
  - a1
- - a2
  - a3
- - a4
  - a5
- - a6
  - a7
- - a8
  - a9
blendshapes: arkit
settle_time: 0.5
