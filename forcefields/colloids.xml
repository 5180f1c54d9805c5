<!-- omm-colloid force field: colloidal spheres on an evaporating droplet.
     Reduced units: length a (nm), energy gamma_D a^2 (kJ/mol). Excluded volume: exp form,
     shifted force at cut_rep * d0 (see omm_colloid.forces.repulsion_expression).
     Per-particle radii and contact angles are createSystem keywords (radii=, contact_angles=),
     read by the CapillaryForce generator (omm_colloid.forcefield). -->
<ForceField>
 <Info><Reference>E. Lauga and M. P. Brenner, Phys. Rev. Lett. 93, 238301 (2004)</Reference></Info>
 <AtomTypes>
  <Type name="colloid" class="colloid" mass="1.0"/>
 </AtomTypes>
 <Residues>
  <Residue name="COL">
   <Atom name="QC" type="colloid"/>
  </Residue>
 </Residues>
 <CustomNonbondedForce energy="step(cut_rep - x)*eps_rep*(exp(zm)*(1 + dz + 0.5*dz*dz) - (exp(p_rep*(1-cut_rep))*(1 - p_rep*(x-cut_rep)))); dz = z - zm; zm = min(z, 10.0); z = max(p_rep*(1-x), p_rep*(1-cut_rep)); x = r/(radius1 + radius2)" bondCutoff="0">
  <GlobalParameter name="eps_rep" defaultValue="0.001"/>
  <GlobalParameter name="p_rep" defaultValue="10000"/>
  <GlobalParameter name="cut_rep" defaultValue="1.01"/>
  <PerParticleParameter name="radius"/>
  <Atom type="colloid" radius="1.0"/>
 </CustomNonbondedForce>
 <CapillaryForce law="fd" regularization="0.05"/>
</ForceField>
