; Tabletop manipulation domain for hwm (LIBERO predicate vocabulary).
; Pick and place are separate steps, as in LIBERO-LoHo's step counts.
(define (domain tabletop)
  (:requirements :strips :typing :negative-preconditions)
  (:types
    movable region - object
    surface container - region
    drawer - container)
  (:predicates
    (on ?o - movable ?s - surface)       ; resting on a surface (table, tray, cabinet top)
    (in ?o - movable ?c - container)     ; inside a container (basket, drawer)
    (grasped ?o - movable)               ; held by the gripper
    (handempty)                          ; the gripper holds nothing
    (open ?c - container)                ; a drawer pulled out
    (closed ?c - container))             ; a drawer pushed in
  (:action pick
    :parameters (?o - movable ?s - surface)
    :precondition (and (handempty) (on ?o ?s))
    :effect (and (grasped ?o) (not (handempty)) (not (on ?o ?s))))
  (:action take-out
    :parameters (?o - movable ?c - container)
    :precondition (and (handempty) (in ?o ?c) (not (closed ?c)))
    :effect (and (grasped ?o) (not (handempty)) (not (in ?o ?c))))
  (:action place
    :parameters (?o - movable ?s - surface)
    :precondition (grasped ?o)
    :effect (and (on ?o ?s) (handempty) (not (grasped ?o))))
  (:action put-in
    :parameters (?o - movable ?c - container)
    :precondition (and (grasped ?o) (not (closed ?c)))
    :effect (and (in ?o ?c) (handempty) (not (grasped ?o))))
  (:action open-drawer
    :parameters (?d - drawer)
    :precondition (and (handempty) (closed ?d))
    :effect (and (open ?d) (not (closed ?d))))
  (:action close-drawer
    :parameters (?d - drawer)
    :precondition (and (handempty) (open ?d))
    :effect (and (closed ?d) (not (open ?d)))))
