; The tabletop domain plus what LIBERO-10's goals need: a stove that is a surface and can be turned on.
; A separate domain so that the built-in models' symbol vocabularies (built from the tabletop domain) stay
; fixed; a task file picks it with `domain: libero`. The microwave of LIBERO-10 is a `drawer` here: a
; container with a door that opens and closes (open-drawer / close-drawer).
(define (domain libero)
  (:requirements :strips :typing :negative-preconditions)
  (:types
    movable region - object
    surface container - region
    drawer - container
    stove - surface)
  (:predicates
    (on ?o - movable ?s - surface)       ; resting on a surface (table, plate, a stove's cook region)
    (in ?o - movable ?c - container)     ; inside a container (basket, drawer, microwave, caddy)
    (grasped ?o - movable)               ; held by the gripper
    (handempty)                          ; the gripper holds nothing
    (open ?c - container)                ; a drawer pulled out, a door open
    (closed ?c - container)              ; a drawer pushed in, a door shut
    (turned-on ?s - stove))              ; a stove's burner on (off where it does not hold)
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
    :effect (and (closed ?d) (not (open ?d))))
  (:action turn-on
    :parameters (?s - stove)
    :precondition (and (handempty) (not (turned-on ?s)))
    :effect (turned-on ?s)))
