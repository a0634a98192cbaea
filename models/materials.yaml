# Material library for digital twins (SI units).
#
# Fields (all required, no others; drake_twin.twin.materials.load_materials is strict):
#   description               what the entry stands for
#   density                   kg/m^3 of the MATERIAL itself (engineering tables)
#   shell_thickness           m, or null. Not null: the object is a thin-walled shell of
#                             this wall thickness (cup, can, basket, cardboard box); mass
#                             and inertia come from surface area x thickness x density
#                             (drake_twin.twin.inertia, thin-shell mode). null: solid.
#   static_friction           Coulomb static coefficient against a typical tabletop
#   dynamic_friction          (laminate / lacquered wood); dynamic <= static (Drake requires it)
#   hydroelastic_modulus      Pa (write 1.0e+6 with the sign: YAML 1.1 reads 1.0e6 as text). NOT Young's modulus: Drake's compliant-hydroelastic
#                             modulus, kept in 1e+5..1e+7 where SAP at h = 1-5 ms settles
#                             (NOTES-drake.md: 1e+6 settled a cube on a box). Stiff
#                             materials (steel, glass, ceramic) are capped at 1e+7 on purpose;
#                             soft ones (foam, fruit, fabric) get their real order of magnitude.
#   hunt_crossley_dissipation s/m. Drake's Hunt-Crossley d; 0 = elastic bounce. Hard
#                             materials bounce (low d), soft ones absorb (high d).
#   mass_rel_std              relative standard deviation of the mass (density x volume)
#   friction_rel_std          relative standard deviation of both friction coefficients
#                             (both used by robustness perturbations of candidate plans)
#
# Sources for the typical values (ranges; the chosen value is near the middle):
#   densities: The Engineering ToolBox, "Densities of Solids" / "Wood Species - Densities";
#     CRC Handbook of Chemistry and Physics (metals, glass); MatWeb (ABS 1.04-1.06 g/cc,
#     PP 0.90-0.91 g/cc, porcelain 2.3-2.5 g/cc); YCB object set (Calli et al. 2015) for
#     checking whole-object masses (foam brick 28 g, soda can empty ~13 g, mug ~0.3 kg).
#   friction: The Engineering ToolBox "Friction and Friction Coefficients" (wood on wood
#     0.25-0.5, aluminium/steel on wood 0.2-0.6, rubber on dry surfaces 0.6-1.0, glass
#     0.2-0.4), Marks' Standard Handbook for Mechanical Engineers, table 3.2.1.
#   uncertainty: spread of the density/friction ranges above plus what a label cannot
#     tell (an empty vs a full can, a solid vs a hollow toy block).

wood:
  description: solid wood (pine 500 .. beech 700 kg/m^3), e.g. a wooden box or block
  density: 600.0
  shell_thickness: null
  static_friction: 0.45
  dynamic_friction: 0.35
  hydroelastic_modulus: 5.0e+6
  hunt_crossley_dissipation: 1.0
  mass_rel_std: 0.2
  friction_rel_std: 0.2

plastic:
  description: hard solid plastic (ABS 1040-1060, PP 900 kg/m^3), e.g. a toy cube
  density: 1050.0
  shell_thickness: null
  static_friction: 0.35
  dynamic_friction: 0.3
  hydroelastic_modulus: 5.0e+6
  hunt_crossley_dissipation: 1.0
  mass_rel_std: 0.25
  friction_rel_std: 0.25

plastic_hollow:
  description: light thin-walled plastic (PP/PS, 1.5 mm wall), e.g. a plastic cup, basket, bottle
  density: 950.0
  shell_thickness: 0.0015
  static_friction: 0.35
  dynamic_friction: 0.3
  hydroelastic_modulus: 2.0e+6
  hunt_crossley_dissipation: 2.0
  mass_rel_std: 0.3
  friction_rel_std: 0.25

ceramic:
  description: glazed porcelain / stoneware (2300-2500 kg/m^3, 4 mm wall), e.g. a mug
  density: 2400.0
  shell_thickness: 0.004
  static_friction: 0.5
  dynamic_friction: 0.4
  hydroelastic_modulus: 1.0e+7
  hunt_crossley_dissipation: 0.5
  mass_rel_std: 0.15
  friction_rel_std: 0.2

metal:
  description: aluminium (2700 kg/m^3) thin-walled can (0.15 mm wall; empty)
  density: 2700.0
  shell_thickness: 0.00015
  static_friction: 0.4
  dynamic_friction: 0.3
  hydroelastic_modulus: 1.0e+7
  hunt_crossley_dissipation: 1.0
  mass_rel_std: 0.4
  friction_rel_std: 0.25

steel:
  description: solid steel (7850 kg/m^3), e.g. cutlery, a tool
  density: 7850.0
  shell_thickness: null
  static_friction: 0.4
  dynamic_friction: 0.3
  hydroelastic_modulus: 1.0e+7
  hunt_crossley_dissipation: 0.5
  mass_rel_std: 0.1
  friction_rel_std: 0.2

cardboard:
  description: paperboard box (600-800 kg/m^3, 1.5 mm wall; empty), e.g. a cutlery box
  density: 700.0
  shell_thickness: 0.0015
  static_friction: 0.5
  dynamic_friction: 0.4
  hydroelastic_modulus: 1.0e+6
  hunt_crossley_dissipation: 3.0
  mass_rel_std: 0.35
  friction_rel_std: 0.2

foam:
  description: solid EVA / polyurethane foam (30-200 kg/m^3; YCB foam brick 28 g = 150 kg/m^3)
  density: 150.0
  shell_thickness: null
  static_friction: 0.8
  dynamic_friction: 0.7
  hydroelastic_modulus: 1.0e+5
  hunt_crossley_dissipation: 10.0
  mass_rel_std: 0.3
  friction_rel_std: 0.2

fruit:
  description: fresh fruit (banana, lemon, apple; 850-1050 kg/m^3, most float)
  density: 950.0
  shell_thickness: null
  static_friction: 0.5
  dynamic_friction: 0.4
  hydroelastic_modulus: 3.0e+5
  hunt_crossley_dissipation: 5.0
  mass_rel_std: 0.15
  friction_rel_std: 0.25

glass:
  description: soda-lime glass (2500 kg/m^3, 3 mm wall), e.g. a drinking glass, jar
  density: 2500.0
  shell_thickness: 0.003
  static_friction: 0.3
  dynamic_friction: 0.25
  hydroelastic_modulus: 1.0e+7
  hunt_crossley_dissipation: 0.5
  mass_rel_std: 0.15
  friction_rel_std: 0.25

rubber:
  description: solid rubber (natural 920 .. SBR 1150 kg/m^3), e.g. a ball, an eraser
  density: 1100.0
  shell_thickness: null
  static_friction: 0.9
  dynamic_friction: 0.8
  hydroelastic_modulus: 5.0e+5
  hunt_crossley_dissipation: 2.0
  mass_rel_std: 0.15
  friction_rel_std: 0.2

paper:
  description: stacked paper, a book, a notepad (700-1150 kg/m^3)
  density: 800.0
  shell_thickness: null
  static_friction: 0.4
  dynamic_friction: 0.35
  hydroelastic_modulus: 2.0e+6
  hunt_crossley_dissipation: 3.0
  mass_rel_std: 0.2
  friction_rel_std: 0.2

fabric:
  description: folded cloth, a towel, a plush toy (bulk 200-400 kg/m^3)
  density: 300.0
  shell_thickness: null
  static_friction: 0.6
  dynamic_friction: 0.5
  hydroelastic_modulus: 1.0e+5
  hunt_crossley_dissipation: 10.0
  mass_rel_std: 0.35
  friction_rel_std: 0.25
